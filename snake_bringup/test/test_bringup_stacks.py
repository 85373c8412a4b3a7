"""snake_bringup.stacks: the one list of processes, its command lines and files."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest
import yaml

from snake_bringup import stacks

REPO = Path(__file__).resolve().parents[2]
CONFIG_SOURCE = REPO / 'snake_bringup' / 'config'
INSTALL = REPO / 'ros2_ws' / 'install'
ALL_SPECS = {spec for specs in stacks.STACKS.values() for spec in specs} | {
    stacks.RECORDER, stacks.EMULATOR, stacks.LOOPBACK}
# The nodes inside a process that runs several (no name remap).
NODES_OF = {stacks.LOOPBACK: {'bridge_node', 'module_emulator'}}


def test_command_line_is_ros2_run_with_files_then_overrides(tmp_path):
    (tmp_path / 'snake_hw_bridge' / 'share' / 'snake_hw_bridge').mkdir(parents=True)
    (tmp_path / 'snake_bringup' / 'share' / 'snake_bringup').mkdir(parents=True)
    command = stacks.command_line(stacks.BRIDGE, tmp_path, {'channel': 'vcan0', 'fake': True})
    config = tmp_path / 'snake_bringup' / 'share' / 'snake_bringup' / 'config'
    assert command == [
        str(tmp_path / 'snake_hw_bridge' / 'lib' / 'snake_hw_bridge' / 'bridge_node'),
        '--ros-args', '-r', '__node:=bridge_node',
        '--params-file', str(config / 'bridge.yaml'),
        '-p', 'channel:=vcan0', '-p', 'fake:=true']


def test_merged_install_layout(tmp_path):
    # colcon --merge-install or /opt/ros/jazzy: one prefix for every package.
    (tmp_path / 'share' / 'snake_gait').mkdir(parents=True)
    assert stacks.executable_path(stacks.GAIT, tmp_path) == tmp_path / 'lib/snake_gait/gait_node'
    assert stacks.config_dir(tmp_path) == tmp_path / 'share/snake_bringup/config'


def test_layered_gait_files_keep_their_order():
    command = stacks.command_line(stacks.GAIT_HARDWARE, INSTALL)
    files = [Path(command[i + 1]).name for i, a in enumerate(command) if a == '--params-file']
    assert files == ['gait.yaml', 'gait_hardware.yaml']


def test_unknown_stack_or_argument_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown stack 'robot'"):
        stacks.stack('robot')
    with pytest.raises(ValueError, match=r"sim stack has no launch argument \['channel'\]"):
        stacks.stack_command_lines('sim', INSTALL, channel='vcan0')


def test_recorder_only_when_asked():
    names = [spec.name for spec, _ in stacks.stack_command_lines('sim', INSTALL)]
    assert names == ['sim_node', 'gait_node', 'energy_monitor']
    recorded = stacks.stack_command_lines('hardware', INSTALL, record=True, bag='/tmp/b')
    assert [spec.name for spec, _ in recorded][-1] == 'recorder'
    assert recorded[-1][1][1:3] == ['--output', '/tmp/b']


def test_terrain_estimator_only_when_asked_and_before_the_recorder():
    plain = [spec.name for spec, _ in stacks.stack_command_lines('hardware', INSTALL)]
    assert 'terrain_estimator' not in plain
    both = stacks.stack_command_lines('sim', INSTALL, terrain=True, record=True, bag='/tmp/b')
    assert [spec.name for spec, _ in both][-2:] == ['terrain_estimator', 'recorder']
    with pytest.raises(ValueError, match="terrain:='maybe' is not one of true, false"):
        stacks.stack_command_lines('sim', INSTALL, terrain='maybe')


def test_both_stacks_share_gait_and_monitor_files():
    sim = {s.executable: s for s in stacks.STACKS['sim']}
    hardware = {s.executable: s for s in stacks.STACKS['hardware']}
    assert sim['energy_monitor'] == hardware['energy_monitor']
    assert hardware['gait_node'].parameter_files[0] == sim['gait_node'].parameter_files[0]


def test_every_parameter_file_is_used_and_names_its_node():
    used = {(name, spec) for spec in ALL_SPECS for name in spec.parameter_files}
    on_disk = {path.name for path in CONFIG_SOURCE.glob('*.yaml')}
    assert on_disk == {name for name, _ in used}, 'config/ and stacks.py disagree'
    for name, spec in used:
        content = yaml.safe_load((CONFIG_SOURCE / name).read_text())
        nodes = NODES_OF.get(spec, {spec.name})
        assert set(content) <= nodes, f'{name}: top-level keys must be node names of {spec}'
        for node in content:
            assert isinstance(content[node]['ros__parameters'], dict), name


def test_parameter_files_installed():
    for name in {name for spec in ALL_SPECS for name in spec.parameter_files}:
        installed = stacks.config_dir(INSTALL) / name
        assert installed.is_file(), f'{installed} missing: run `make build`'
        assert installed.read_text() == (CONFIG_SOURCE / name).read_text()


def test_can_argument_defaults_are_the_bridge_file_defaults():
    bridge = yaml.safe_load((CONFIG_SOURCE / 'bridge.yaml').read_text())
    parameters = bridge['bridge_node']['ros__parameters']
    for argument in stacks.launch_arguments('hardware'):
        if argument.nodes:
            assert stacks.BRIDGE in argument.nodes
            assert str(parameters[argument.name]) == argument.default, argument.name


def test_sim_argument_defaults_are_the_file_defaults():
    files = {spec: yaml.safe_load((CONFIG_SOURCE / spec.parameter_files[0]).read_text())
             [spec.name]['ros__parameters'] for spec in (stacks.SIM, stacks.ENERGY_MONITOR)}
    for argument in stacks.launch_arguments('sim'):
        for spec in argument.nodes:
            assert str(files[spec][argument.name]) == argument.default, (spec, argument.name)


def test_the_recorder_stops_after_the_nodes_it_records(tmp_path):
    """Real processes: each writes its name when SIGINT reaches it, and waits for it
    (a ready file says the handler is in place, so no signal arrives before it)."""
    from snake_bringup.starter import start_children, stop_children
    script = ('import pathlib, signal, sys, time\n'
              'name, log = sys.argv[1], pathlib.Path(sys.argv[2])\n'
              'def stop(*_):\n'
              '    with log.open("a") as f: f.write(name + "\\n")\n'
              '    sys.exit(0)\n'
              'signal.signal(signal.SIGINT, stop)\n'
              'pathlib.Path(sys.argv[3]).touch()\n'
              'while True: time.sleep(0.05)\n')
    order_log = tmp_path / 'stopped'
    specs = stacks.stack('sim', record=True)
    commands = [(spec, [sys.executable, '-c', script, spec.name, str(order_log),
                        str(tmp_path / f'{spec.name}.ready')]) for spec in specs]
    children = start_children(commands, dict(os.environ), tmp_path / 'logs')
    try:
        deadline = time.monotonic() + 60
        while not all((tmp_path / f'{spec.name}.ready').exists() for spec in specs):
            assert time.monotonic() < deadline, 'the stand-in processes did not start'
            time.sleep(0.05)
    finally:
        codes = stop_children(children)
    assert set(codes.values()) == {0}
    stopped = order_log.read_text().split()
    assert stopped == [spec.name for spec in reversed(specs[:-1])] + ['recorder']
