"""The body shared by ``sim.launch.py`` and ``hardware.launch.py``.

Builds one ``launch_ros`` Node per :class:`snake_bringup.stacks.NodeSpec` of
the stack (the same list the pip-only starter runs), with the parameter files
from ``share/snake_bringup/config`` and the stack's launch arguments.  On its
own, ``ros2 launch snake_bringup stack.launch.py`` launches the sim stack.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from snake_bringup import stacks


def describe_stack(stack_name: str) -> LaunchDescription:
    config = Path(get_package_share_directory(stacks.CONFIG_PACKAGE)) / 'config'
    arguments = stacks.launch_arguments(stack_name)
    values = {argument.name: LaunchConfiguration(argument.name) for argument in arguments}
    actions = [DeclareLaunchArgument(argument.name, default_value=argument.default,
                                     description=argument.description)
               for argument in arguments]
    for spec in stacks.stack(stack_name):
        parameters = stacks.node_parameters(spec, arguments, values)
        actions.append(Node(**stacks.launch_node_arguments(spec, config, parameters)))
    actions.append(Node(
        **stacks.launch_node_arguments(stacks.RECORDER, config,
                                       arguments=stacks.recorder_arguments(values['bag'])),
        condition=IfCondition(values['record'])))
    return LaunchDescription(actions)


def generate_launch_description():
    return describe_stack('sim')
