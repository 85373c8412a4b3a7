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
import yaml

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
    def perform(self, context):
        return context[self.args[0]]


class FakeOpaqueFunction(_Recorded):
    def execute(self, context):
        return self.kwargs['function'](context)


class FakeShutdown(_Recorded):
    pass


class FakeNode(_Recorded):
    built = 0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        FakeNode.built += 1


@pytest.fixture
def fake_launch(monkeypatch):
    modules = {
        'launch': {'LaunchDescription': FakeLaunchDescription},
        'launch.actions': {'DeclareLaunchArgument': FakeDeclareLaunchArgument,
                           'OpaqueFunction': FakeOpaqueFunction, 'Shutdown': FakeShutdown},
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


def launched_nodes(description: FakeLaunchDescription, **given) -> list[FakeNode]:
    """What launch would do: declare the arguments (a value outside ``choices`` stops it,
    as DeclareLaunchArgument does), then run the OpaqueFunctions in order."""
    declared = [e for e in description.entities if isinstance(e, FakeDeclareLaunchArgument)]
    unknown = set(given) - {d.name for d in declared}
    assert not unknown, f'not declared by the launch file: {unknown}'
    configurations = {d.name: d.kwargs['default_value'] for d in declared} | given
    for d in declared:
        choices = d.kwargs.get('choices')
        if choices is not None and configurations[d.name] not in choices:
            raise ValueError(f'{d.name}: {configurations[d.name]!r} not in {choices}')
    nodes = []
    for entity in description.entities:
        if isinstance(entity, FakeOpaqueFunction):
            nodes += entity.execute(configurations)
    return nodes


def started_processes(description: FakeLaunchDescription, **given) -> list[list[str]]:
    """argv of every Node the description would start with launch arguments ``given``."""
    commands = []
    for node in launched_nodes(description, **given):
        k = node.kwargs
        command = [str(INSTALL / k['package'] / 'lib' / k['package'] / k['executable']),
                   *k.get('arguments', []), '--ros-args']
        if k['name'] is not None:
            command += ['-r', f'__node:={k["name"]}']
        for entry in k.get('parameters', []):
            if isinstance(entry, dict):
                for key, value in entry.items():
                    command += ['-p', f'{key}:={stacks._yaml_scalar(value)}']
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


@pytest.mark.parametrize('stack_name, given', [
    ('sim', {}), ('sim', {'record': 'true'}),
    ('sim', {'surface': 'paper_fig3', 'friction': 'coulomb', 'real_time_factor': '2'}),
    ('hardware', {}), ('hardware', {'record': 'true'}),
    ('hardware', {'interface': 'socketcan', 'channel': 'vcan0'}),
    ('hardware', {'emulator': 'true', 'channel': 'vcan0'}),
    ('hardware', {'loopback': 'true'}),
])
def test_launch_starts_what_the_starter_starts(fake_launch, stack_name, given):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    given = {'bag': '/tmp/snake-test-bag-that-does-not-exist', **given}
    assert started_processes(description, **given) == starter_commands(stack_name, **given)


def test_hardware_launch_passes_can_arguments_to_the_bridge(fake_launch):
    description = describe(INSTALLED_LAUNCH / 'hardware.launch.py')
    launched = started_processes(description, interface='socketcan', channel='vcan0')
    (bridge,) = [c for c in launched if c[0].endswith('/bridge_node')]
    assert bridge[-4:] == ['-p', 'interface:=socketcan', '-p', 'channel:=vcan0']
    with pytest.raises(AssertionError, match='not declared'):
        started_processes(describe(INSTALLED_LAUNCH / 'sim.launch.py'), channel='vcan0')


def test_emulator_and_loopback_options(fake_launch):
    description = describe(INSTALLED_LAUNCH / 'hardware.launch.py')
    emulated = started_processes(description, emulator='true', channel='vcan0')
    assert [Path(c[0]).name for c in emulated] == ['module_emulator', 'bridge_node', 'gait_node',
                                                   'energy_monitor']
    assert emulated[0][-4:] == ['-p', 'interface:=socketcan', '-p', 'channel:=vcan0']
    loopback = started_processes(description, loopback='true')
    assert [Path(c[0]).name for c in loopback] == ['bridge_loopback', 'gait_node',
                                                   'energy_monitor']
    assert '__node:=bridge_loopback' not in loopback[0]   # its two nodes keep their names


def test_sim_stack_runs_on_sim_time(fake_launch):
    description = describe(INSTALLED_LAUNCH / 'sim.launch.py')
    for command in started_processes(description, record='true',
                                     bag='/tmp/snake-test-bag-that-does-not-exist'):
        assert command[-2:] == ['-p', 'use_sim_time:=true'] or \
            'use_sim_time:=true' in command, command
    sim = yaml.safe_load((stacks.config_dir(INSTALL) / 'sim.yaml').read_text())
    assert sim['sim_node']['ros__parameters']['publish_clock'] is True
    hardware = started_processes(describe(INSTALLED_LAUNCH / 'hardware.launch.py'))
    assert not any('use_sim_time:=true' in command for command in hardware)


ENUMERATED = {'record', 'interface', 'emulator', 'loopback', 'surface', 'friction'}


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_every_enumerated_argument_declares_its_choices(fake_launch, stack_name):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    declared = {e.name: e.kwargs for e in description.entities
                if isinstance(e, FakeDeclareLaunchArgument)}
    for name, kwargs in declared.items():
        argument = next(a for a in stacks.launch_arguments(stack_name) if a.name == name)
        if name in ENUMERATED or kwargs['default_value'] in ('true', 'false'):
            assert kwargs.get('choices') == list(argument.choices), name
            assert kwargs['default_value'] in kwargs['choices'], name
        else:
            assert argument.check is not None, f'{name}: free-form but never checked'
    assert ENUMERATED & set(declared), declared


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_arguments_are_checked_before_any_node_exists(fake_launch, stack_name):
    """Top level: the declarations, then one OpaqueFunction; every Node comes out of it,
    built only after all arguments resolved and passed stacks.resolve_arguments."""
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    kinds = [type(e) for e in description.entities]
    first_function = kinds.index(FakeOpaqueFunction)
    assert set(kinds[:first_function]) == {FakeDeclareLaunchArgument}
    assert FakeNode not in kinds
    tree = ast.parse((LAUNCH_SOURCE / 'stack.launch.py').read_text())
    (nodes,) = [f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) and f.name == 'nodes']
    calls = [ast.unparse(c.func) for c in ast.walk(nodes) if isinstance(c, ast.Call)]
    assert calls.index('stacks.resolve_arguments') < calls.index('Node')
    bad = {'sim': [{'record': 'maybe'}, {'real_time_factor': '-1'}, {'surface': 'ice'}],
           'hardware': [{'record': 'maybe'}, {'interface': 'virtual'}, {'emulator': 'true'},
                        {'loopback': 'true', 'emulator': 'true'}]}[stack_name]
    (function,) = [e for e in description.entities if isinstance(e, FakeOpaqueFunction)]
    declared = {e.name: e.kwargs['default_value'] for e in description.entities
                if isinstance(e, FakeDeclareLaunchArgument)}
    for given in bad:
        FakeNode.built = 0
        with pytest.raises(ValueError):
            launched_nodes(description, **given)
        with pytest.raises(ValueError):          # the function alone refuses it too
            function.execute(declared | given)
        assert FakeNode.built == 0, given


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_the_stack_ends_when_any_process_exits(fake_launch, stack_name):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    for node in launched_nodes(description, record='true',
                               bag='/tmp/snake-test-bag-that-does-not-exist'):
        assert isinstance(node.kwargs.get('on_exit'), FakeShutdown), node.kwargs


@pytest.mark.parametrize('stack_name', sorted(stacks.STACKS))
def test_everything_launched_exists_in_the_install_tree(fake_launch, stack_name):
    description = describe(INSTALLED_LAUNCH / f'{stack_name}.launch.py')
    for command in started_processes(description, record='true',
                                     bag='/tmp/snake-test-bag-that-does-not-exist'):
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


@pytest.mark.parametrize('module', ['starter.py', 'demo.py'])
def test_starter_takes_its_processes_from_the_same_list(module):
    """The starter (snake_bringup/starter.py, its demo in demo.py) builds no node list of its own."""
    tree = ast.parse((REPO / 'snake_bringup' / 'snake_bringup' / module).read_text())
    calls = {ast.unparse(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    assert 'stacks.stack_command_lines' in calls
    assert not any(call.endswith('NodeSpec') for call in calls)
