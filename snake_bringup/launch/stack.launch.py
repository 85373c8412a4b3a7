"""The body shared by ``sim.launch.py`` and ``hardware.launch.py``.

Declares the stack's launch arguments (enumerated ones with ``choices``), then
one ``OpaqueFunction`` that resolves and checks every argument together
(:func:`snake_bringup.stacks.resolve_arguments`: choices, free-form values,
combinations such as ``interface:=virtual`` without ``loopback:=true``) and
only then returns one ``launch_ros`` Node per process of the stack (the same
list the pip-only starter runs, :func:`snake_bringup.stacks.stack_processes`).
A bad value therefore stops the launch before any process starts.  Every
process is essential: when one exits (the bridge without its bus, say) the
whole launch shuts down.  On its own, ``ros2 launch snake_bringup
stack.launch.py`` launches the sim stack.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from snake_bringup import stacks


def describe_stack(stack_name: str) -> LaunchDescription:
    arguments = stacks.launch_arguments(stack_name)
    declarations = [DeclareLaunchArgument(argument.name, default_value=argument.default,
                                          description=argument.description,
                                          **({'choices': list(argument.choices)}
                                             if argument.choices else {}))
                    for argument in arguments]

    def nodes(context):
        given = {argument.name: LaunchConfiguration(argument.name).perform(context)
                 for argument in arguments}
        settings = stacks.resolve_arguments(stack_name, given, arguments)   # ValueError: stop
        config = Path(get_package_share_directory(stacks.CONFIG_PACKAGE)) / 'config'
        return [Node(**stacks.launch_node_arguments(spec, config, parameters, own),
                     on_exit=Shutdown(reason=f'{spec.name} exited: the stack ends with it'))
                for spec, parameters, own in stacks.stack_processes(stack_name, settings,
                                                                    arguments)]

    return LaunchDescription(declarations + [OpaqueFunction(function=nodes)])


def generate_launch_description():
    return describe_stack('sim')
