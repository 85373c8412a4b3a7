"""``start sim|hardware``, run as users run it: bad arguments, the loopback hardware stack.

* A bad launch argument value: one line on stderr, exit code 2, and no process
  started (the starter starts its processes in sessions of their own, so the
  test looks for any process of ours in the whole process table).
* ``start hardware loopback:=true``: the hardware stack without hardware or
  vcan (bridge and emulated modules in one process on a python-can virtual bus)
  runs end to end: the gait's trajectory reaches the bridge, the emulated
  modules move, /joint_states follow, the energy monitor reports power; then
  SIGKILL to the bridge process ends the whole stack (exit code 1, reason
  printed, no process left).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from conftest import NodeProcess
from snake_description import interface

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / 'ros2_ws' / 'install'
START = INSTALL / 'snake_bringup' / 'lib' / 'snake_bringup' / 'start'
MONITOR_STATUS = 'snake_gait: energy_monitor'


def our_processes(domain_id: str) -> set[int]:
    """pids of processes running an executable of this install tree (not the starter)
    on this test's ROS domain (other tests may run beside)."""
    found = set()
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        text = [a.decode(errors='replace') for a in argv if a]
        if any(str(INSTALL / 'snake_') in a and '/lib/' in a and not a.endswith('/start')
               for a in text) and _environment(entry).get('ROS_DOMAIN_ID') == domain_id:
            found.add(int(entry.name))
    return found


def _environment(entry: Path) -> dict:
    try:
        items = (entry / 'environ').read_bytes().split(b'\0')
    except OSError:
        return {}
    return dict(item.decode(errors='replace').partition('=')[::2] for item in items if item)


@pytest.mark.parametrize('arguments, reason', [
    (['sim', 'record:=maybe'], "record:='maybe' is not one of true, false"),
    (['sim', 'friction:=sticky'], 'friction'),
    (['sim', 'surface:=ice'], 'surface'),
    (['sim', 'real_time_factor:=fast'], 'real_time_factor'),
    (['sim', 'channel:=vcan0'], 'no launch argument'),
    (['hardware', 'record:=yes'], 'record'),
    (['hardware', 'interface:=kvaser'], 'interface'),
    (['hardware', 'interface:=virtual'], "python-can's virtual bus exists only inside one"),
    (['hardware', 'emulator:=true'], 'virtual CAN channel'),
    (['hardware', 'emulator:=true', 'loopback:=true'], 'already runs the emulated modules'),
    (['hardware', 'loopback:=maybe'], 'loopback'),
    (['demo', 'friction:=sticky'], 'friction'),
])
def test_a_bad_argument_is_one_line_exit_2_and_starts_nothing(ros_env, tmp_path, arguments,
                                                              reason):
    domain = ros_env['ROS_DOMAIN_ID']
    before = our_processes(domain)
    done = subprocess.run([str(START), *arguments, '--logs' if arguments[0] != 'demo'
                           else '--output', str(tmp_path / 'out')],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('start: error: ') and reason in lines[0], \
        done.stderr
    assert not (tmp_path / 'out').exists(), 'logs written: something was started'
    assert our_processes(domain) <= before


def spin_until_value(ros_node, statuses, key, predicate, timeout):
    def ok():
        value = statuses.get(MONITOR_STATUS, {}).get(key)
        try:
            return value is not None and predicate(float(value))
        except ValueError:
            return False
    return ros_node.spin_until(ok, timeout)


@pytest.mark.slow
def test_loopback_hardware_stack_runs_end_to_end_and_ends_with_the_bridge(ros_env, ros_node,
                                                                          tmp_path):
    starter = NodeProcess([str(START), 'hardware', 'loopback:=true',
                           '--logs', str(tmp_path / 'logs')], ros_env)
    try:
        starter.wait_for_output(r'hardware stack running \(bridge_loopback, gait_node, '
                                r'energy_monitor', timeout=30)
        states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC,
                                  qos_profile_sensor_data)
        statuses = {}
        ros_node.create_subscription(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
            lambda msg: statuses.update({s.name: {kv.key: kv.value for kv in s.values}
                                         for s in msg.status}), 50)
        # The operator's order (docs/on_the_robot.md): modules first, then the wave.
        # The bridge refuses while a module has not reported yet: ask again on each
        # new joint state until it accepts (deadline 30 s).
        deadline = time.monotonic() + 30
        while not (answer := ros_node.call(SetBool, '/bridge_node/enable',
                                           SetBool.Request(data=True), timeout=30)).success:
            assert 'silent' in answer.message and time.monotonic() < deadline, answer.message
            seen = len(states)
            ros_node.spin_until(lambda seen=seen: len(states) > seen, 5)
        answer = ros_node.call(SetBool, '/gait_node/enable', SetBool.Request(data=True),
                               timeout=30)
        assert answer.success, answer.message
        # The emulated modules follow the wave: joint states swing, the monitor sees power.
        assert ros_node.spin_until(
            lambda: len(states) > 300 and np.ptp([s.position[0] for s in states[-300:]]) > 0.5,
            60), f'joints do not swing: {states[-1].position if states else "no states"}'
        # Deadline, not a bound: whole gait periods in the monitor's window take longer
        # on a loaded machine (it once missed 60 s while another suite ran beside it).
        assert spin_until_value(ros_node, statuses, 'power_in',
                                lambda p: math.isfinite(p) and p > 0, 180), statuses
        assert spin_until_value(ros_node, statuses, 'tracking_error_rms',
                                math.isfinite, 30), statuses
        assert list(states[-1].name) == [f'joint_{k}' for k in range(1, 9)]
        assert starter.proc.poll() is None

        # The bridge dies: the stack ends with it, non-zero, and says why.
        stack = our_processes(ros_env['ROS_DOMAIN_ID'])
        (bridge,) = [pid for pid in stack
                     if b'bridge_loopback' in Path(f'/proc/{pid}/cmdline').read_bytes()]
        os.kill(bridge, signal.SIGKILL)
        code = starter.wait_exit(60)
        assert code == 1, starter.output()
        starter.wait_for_output(r'bridge_loopback exited with code -9, and the stack ends '
                                r'with it', timeout=5)
        leftovers = stack & our_processes(ros_env['ROS_DOMAIN_ID'])
        assert not leftovers, f'still running after the stack ended: {leftovers}'
    finally:
        starter.stop()
