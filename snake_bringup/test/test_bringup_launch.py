"""The launch files, run against a recording stand-in for ``launch``/``launch_ros``.

``launch`` is not on PyPI, so ``ros2 launch`` cannot run here.  The launch files
are executed with small fakes of the few classes they use; the fakes record
what a real ``launch_ros`` Node would start, and the tests turn that into the
command line launch_ros would run (parameter files and dict overrides in
order, as ``--params-file``; arguments before ``--ros-args``) and compare it
with the starter's :func:`snake_bringup.stacks.command_line`.
"""
from __future__ import annotations

import ast
import os
import runpy
import sys
import types
from pathlib import Path

import pytest

from snake_bringup import stacks

REPO = Path(__file__).resolve().parents[2]
LAUNCH_SOURCE = REPO / 'snake_bringup' / 'launch'
INSTALL = REPO / 'ros2_ws' / 'install'
INSTALLED_LAUNCH = INSTALL / 'snake_bringup' / 'share' / 'snake_bringup' / 'launch'


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class FakeLaunchDescription(_Recorded):
    @property
    def entities(self):
        return list(self.args[0])


class FakeDeclareLaunchArgument(_Recorded):
    @property
    def name(self):
        return self.args[0]


class FakeLaunchConfiguration(_Recorded):
    pass


class FakeIfCondition(_Recorded):
    pass


class FakeNode(_Recorded):
    pass


@pytest.fixture
def fake_launch(monkeypatch):
    modules = {
        'launch': {'LaunchDescription': FakeLaunchDescription},
        'launch.actions': {'DeclareLaunchArgument': FakeDeclareLaunchArgument},
        'launch.conditions': {'IfCondition': FakeIfCondition},
        'launch.substitutions': {'LaunchConfiguration': FakeLaunchConfiguration},
        'launch_ros': {},
        'launch_ros.actions': {'Node': FakeNode},
    }
    for name, attributes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)


def describe(launch_file: Path) -> FakeLaunchDescription:
    return runpy.run_path(str(launch_file))['generate_launch_description']()


def resolve(value, configurations: dict):
    if isinstance(value, FakeLaunchConfiguration):
        return configurations[value.args[0]]
    return value


def started_processes(description: FakeLaunchDescription, **given) -> list[list[str]]:
    """argv of every Node the description would start with launch arguments ``given``."""
    declared = [e for e in description.entities if isinstance(e, FakeDeclareLaunchArgument)]
    unknown = set(given) - {d.name for d in declared}
    assert not unknown, f'not declared by the launch file: {unknown}'
    configurations = {d.name: d.kwargs['default_value'] for d in declared} | given
    commands = []
    for node in (e for e in description.entities if isinstance(e, FakeNode)):
        condition = node.kwargs.get('condition')
        if condition is not None and resolve(condition.args[0], configurations) != 'true':
            continue
        k = node.kwargs
        command = [str(INSTALL / k['package'] / 'lib' / k['package'] / k['executable']),
                   *(resolve(a, configurations) for a in k.get('arguments', [])),
                   '--ros-args', '-r', f'__node:={k["name"]}']
        for entry in k.get('parameters', []):
            if isinstance(entry, dict):
                for key, value in entry.items():
                    command += ['-p', f'{key}:={resolve(value, configurations)}']
            else:
                command += ['--params-file', os.path.realpath(entry)]
        commands.append(command)
    return commands


def starter_commands(stack_name: str, **values) -> list[list[str]]:
    """What the pip-only starter runs for the same launch arguments."""
    return [[os.path.realpath(arg) if arg.endswith('.yaml') else arg for arg in command]
            for _, command in stacks.stack_command_lines(stack_name, INSTALL, **values)]


@pytest.mark.parametrize('path', sorted(LAUNCH_SOURCE.glob('*.launch.py')), ids=lambda p: p.name)
def test_launch_file_parses(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions


def test_launch_files_are_installed():
    for name in ('sim.launch.py', 'hardware.launch.py', 'stack.launch.py'):
        installed = INSTALLED_LAUNCH / name
        assert installed.is_file(), f'{installed} missing: run `make build`'
        assert installed.read_text() == (LAUNCH_SOURCE / name).read_text()


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
@pytest.mark.parametrize('record', [False, True])
def test_launch_starts_what_the_starter_starts(fake_launch, stack_name, record):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    bag = '/tmp/snake-test-bag'
    launched = started_processes(description, record=str(record).lower(), bag=bag)
    assert launched == starter_commands(stack_name, record=record, bag=bag)


def test_hardware_launch_passes_can_arguments_to_the_bridge(fake_launch):
    description = describe(INSTALLED_LAUNCH / 'hardware.launch.py')
    launched = started_processes(description, interface='socketcan', channel='vcan0')
    assert launched == starter_commands('hardware', interface='socketcan', channel='vcan0')
    (bridge,) = [c for c in launched if c[0].endswith('/bridge_node')]
    assert bridge[-4:] == ['-p', 'interface:=socketcan', '-p', 'channel:=vcan0']
    with pytest.raises(AssertionError, match='not declared'):
        started_processes(describe(INSTALLED_LAUNCH / 'sim.launch.py'), channel='vcan0')


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_everything_launched_exists_in_the_install_tree(fake_launch, stack_name):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    for command in started_processes(description, record='true'):
        assert os.access(command[0], os.X_OK), f'{command[0]} missing: run `make build`'
        files = [command[i + 1] for i, arg in enumerate(command) if arg == '--params-file']
        for path in files:
            assert Path(path).is_file(), path


def test_default_bag_is_new_per_run_under_the_bag_dir(fake_launch, monkeypatch):
    monkeypatch.setenv(stacks.BAG_DIR_ENV, '/bags')
    description = describe(INSTALLED_LAUNCH / 'sim.launch.py')
    (bag,) = [e.kwargs['default_value'] for e in description.entities
              if isinstance(e, FakeDeclareLaunchArgument) and e.name == 'bag']
    assert Path(bag).parent == Path('/bags') and Path(bag).name.startswith('sim_')


def test_starter_takes_its_processes_from_the_same_list():
    """The starter (snake_bringup/starter.py) builds no node list of its own."""
    tree = ast.parse((REPO / 'snake_bringup' / 'snake_bringup' / 'starter.py').read_text())
    calls = {ast.unparse(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    assert 'stacks.stack_command_lines' in calls
    assert not any(call.endswith('NodeSpec') for call in calls)
