"""Each stack's nodes started with their parameter files take every value in them.

rclpy silently ignores a file entry that names no declared parameter, so a
typo in config/*.yaml would not stop a node: the test asks each running node
(``~/get_parameters``) for every name in its files and compares the values.
A value of the wrong type stops the node at start-up, which the test sees too.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from snake_bringup import stacks

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
CONFIG = stacks.config_dir(REPO / 'ros2_ws' / 'install')
# Only for this test: no CAN hardware here, the bridge runs on python-can's
# in-process virtual bus.
TEST_OVERRIDES = {stacks.BRIDGE: {'interface': 'virtual', 'channel': 'snake_bringup_test'}}


def expected_values(spec: stacks.NodeSpec) -> dict:
    """The spec's files merged in order (later wins), then the test's overrides."""
    values = {}
    for path in stacks.parameter_file_paths(spec, CONFIG):
        values.update(yaml.safe_load(path.read_text())[spec.name]['ros__parameters'])
    return values | TEST_OVERRIDES.get(spec, {})


def node_parameters(ros_node, spec, names) -> dict:
    """{name: value} of the running node; None for a name it does not declare."""
    listed = ros_node.call(ListParameters, f'/{spec.name}/list_parameters',
                           ListParameters.Request(), timeout=10.0).result.names
    declared = [name for name in names if name in listed]
    response = ros_node.call(GetParameters, f'/{spec.name}/get_parameters',
                             GetParameters.Request(names=declared), timeout=10.0)
    values = dict(zip(declared, (parameter_value_to_python(v) for v in response.values)))
    return {name: values.get(name) for name in names}


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_nodes_take_every_value_of_their_files(launch_node, ros_node, stack_name):
    processes = {}
    for spec in stacks.stack(stack_name):
        arguments = stacks.ros_arguments(spec, CONFIG, TEST_OVERRIDES.get(spec))
        processes[spec] = launch_node(spec.package, spec.executable, *arguments)
    for spec, process in processes.items():
        expected = expected_values(spec)
        try:
            actual = node_parameters(ros_node, spec, sorted(expected))
        except TimeoutError as error:
            pytest.fail(f'{spec.name} did not answer ({error}):\n{process.output()}')
        undeclared = sorted(name for name, value in actual.items() if value is None)
        assert not undeclared, f'{spec.name} declares no {undeclared} (in ' \
                               f'{list(spec.parameter_files)})'
        assert actual == expected, spec.name
        assert process.proc.poll() is None, process.output()
