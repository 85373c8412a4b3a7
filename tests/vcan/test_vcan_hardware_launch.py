"""``start hardware emulator:=true channel:=vcan0``: the user's stack without a robot, on vcan0.

What a user without a robot runs on a machine with vcan, here inside the VM:
the plain-Python starter (``ros2_ws/install/snake_bringup/lib/snake_bringup/start``)
starts module_emulator, bridge_node, gait_node and energy_monitor, each in a
session of its own, the emulator and the bridge on vcan0 (python-can socketcan,
through the kernel). The only additions are for the emulated CPU (one TCG vCPU
runs about 50x slower than the host): ``params_file:=`` with the lowered rates
and looser watchdogs that ``test_vcan_stack.py`` runs its separate processes
with, and this module's own ``--domain-id``. The stack is started once for the
module (a node takes 15-30 s to start here) and the tests run in file order:

1. all nine modules (head included) report to the bridge;
2. after ``/bridge_node/enable`` then ``/gait_node/enable`` (the operator's
   order), /joint_states come back for all eight joints, the modules report OK
   and ENABLED, and the joints follow the gait: each swings, in phase with the
   gait's own trajectory (correlation with it, interpolated at the states' stamps);
3. the energy monitor publishes a finite P_in over those joint states;
4. SIGINT to the starter ends every process: exit code 0 (every node exited
   cleanly on its first signal, the starter's documented code), none left.
"""
from __future__ import annotations

import math
import os
import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from stack_probe import StackProbe
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / 'ros2_ws' / 'install'
START = INSTALL / 'snake_bringup' / 'lib' / 'snake_bringup' / 'start'
DESCRIPTION = load_description()
N_JOINTS = DESCRIPTION.n_joints
NODE_IDS = DESCRIPTION.can.node_ids
JOINT_NAMES = list(DESCRIPTION.joint_names)
# This module's own domain (the session's other modules use the session's).
DOMAIN_ID = 61
PROCESSES = ('module_emulator', 'bridge_node', 'gait_node', 'energy_monitor')
MONITOR_STATUS = 'snake_gait: energy_monitor'

# The emulated CPU's parameter file (params_file:=), layered over every node's own:
# half the rates of test_vcan_stack.py's separate processes (see there and
# docs/vcan_tests.md), as the starter adds its own ROS node and the energy monitor, and
# the nodes log to /rosout: at that file's rates (control 10 Hz, emulator tick 50 ms,
# STATUS 0.5 s) on a loaded host the emulated modules went silent for 5 s at a time and
# the energy monitor (niceness +5 from the starter) had not started after 7 min.
# Control 5 Hz, gait 2 Hz with a 3 s horizon, diagnostics 2 s, feedback timeout 50
# cycles (10 s), command timeouts 3 s / 8 s; the emulator's watchdog 3 s, servo
# sub-step 10 ms, tick 0.1 s, STATUS period 1 s. The gait is the stack's (gait.yaml:
# alpha 0.7, beta 0.8) at omega 1 rad/s instead of 3.
GAIT_OMEGA = 1.0             # rad/s
SLOW_CPU_PARAMETERS = {
    'bridge_node': {'ros__parameters': {
        'control_rate_hz': 5.0, 'diagnostics_period_s': 2.0, 'feedback_timeout_cycles': 50,
        'status_timeout_s': 10.0, 'command_timeout_s': 3.0, 'disable_timeout_s': 8.0}},
    'module_emulator': {'ros__parameters': {
        'diagnostics_period_s': 2.0, 'watchdog_timeout_s': 3.0, 'servo_substep_s': 0.01,
        'tick_period_s': 0.1, 'status_period_s': 1.0}},
    'gait_node': {'ros__parameters': {
        'omega': GAIT_OMEGA, 'rate_hz': 2.0, 'horizon_s': 3.0, 'horizon_points': 16}},
}
GAIT_ALPHA = yaml.safe_load((REPO / 'snake_bringup' / 'config' / 'gait.yaml').read_text())[
    'gait_node']['ros__parameters']['alpha']

# The emulated modules stand for microcontrollers of their own: as in test_vcan_stack.py
# they get the emulated CPUs first (the guest runs as root); the starter leaves the rest.
EMULATOR_NICENESS = -10
STARTUP_S = 300.0    # s, deadline for the stack to come up (15-30 s per node when quiet)
WAIT_S = 120.0       # s, deadline for conditions that hold within a second on the host
STOP_S = 300.0       # s, deadline for the starter to stop (its own grace: 10 s per step)
# s of joint states the "follows the gait" check looks at: one gait period after the
# ramp-in (description's ramp_time).
FOLLOW_WINDOW_S = 2 * math.pi / GAIT_OMEGA
# Each joint swings +/- 2*alpha; over a period it must cover at least half of that.
MIN_SWING = 2 * GAIT_ALPHA
# In phase with the gait's trajectory: a pure delay d lowers the correlation to
# cos(omega*d), 0.7 at 0.8 s; a joint that holds or lags by a joint's phase step
# beta = 0.8 rad (a wrong order) scores far less or, for the swapped ends, negative.
MIN_CORRELATION = 0.7


def our_processes() -> dict[int, str]:
    """pid -> executable name of every process of this install tree on DOMAIN_ID,
    the starter itself included."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = [a.decode(errors='replace') for a in
                    (entry / 'cmdline').read_bytes().split(b'\0') if a]
            environ = (entry / 'environ').read_bytes().split(b'\0')
            state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state == 'Z':          # exited, not reaped yet by its parent
            continue
        names = [Path(a).name for a in argv if str(INSTALL / 'snake_') in a and '/lib/' in a]
        env = dict(item.decode(errors='replace').partition('=')[::2] for item in environ if item)
        if names and env.get('ROS_DOMAIN_ID') == str(DOMAIN_ID):
            found[int(entry.name)] = names[0]
    return found


@dataclass
class Stack:
    starter: object                   # the root conftest's NodeProcess
    logs: Path
    pids: dict = field(default_factory=dict)      # pid -> executable name, while running

    def log(self, name: str) -> str:
        path = self.logs / f'{name}.log'
        return path.read_text(errors='replace') if path.exists() else ''

    def log_tails(self, lines: int = 25) -> str:
        """The starter's output and the last lines of each node's log, for failures."""
        return f'\n--- start ---\n{self.starter.output()}' + ''.join(
            f'\n--- {name} ---\n' + ''.join(self.log(name).splitlines(True)[-lines:])
            for name in PROCESSES)

    def wait_for_log(self, name: str, pattern: str, timeout: float) -> None:
        """Until ``name``'s log matches ``pattern`` (polled; fails if the starter ends)."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while not regex.search(self.log(name)):
            assert self.starter.proc.poll() is None, f'the starter ended{self.log_tails()}'
            assert time.monotonic() < deadline, \
                f'{pattern!r} not in {name}.log within {timeout} s{self.log_tails()}'
            self.starter.wait_exit(0.5)          # a poll interval that ends with the starter


@pytest.fixture
def ros_env(monkeypatch, vcan_ros_settings) -> dict:
    """This module's domain for the test's probe node (``ros_node``)."""
    for key, value in {**vcan_ros_settings, 'ROS_DOMAIN_ID': str(DOMAIN_ID)}.items():
        monkeypatch.setenv(key, value)
    return dict(os.environ)


@pytest.fixture(scope='module')
def stack(root_conftest, vcan_ros_settings, tmp_path_factory):
    """``start hardware emulator:=true channel:=vcan0 interface:=socketcan params_file:=...``
    running, every node up and the nine modules heard by the bridge."""
    work = tmp_path_factory.mktemp('hardware_launch')
    params_file = work / 'slow_cpu.yaml'
    params_file.write_text(yaml.safe_dump(SLOW_CPU_PARAMETERS))
    logs = work / 'logs'
    env = {**os.environ, **vcan_ros_settings, 'ROS_DOMAIN_ID': str(DOMAIN_ID)}
    starter = root_conftest.NodeProcess(
        [str(START), 'hardware', 'emulator:=true', 'channel:=vcan0', 'interface:=socketcan',
         f'params_file:={params_file}', '--domain-id', str(DOMAIN_ID), '--logs', str(logs)],
        env)
    stack = Stack(starter, logs)
    try:
        starter.wait_for_output(r'hardware stack running \(' + ', '.join(PROCESSES), STARTUP_S)
        for pid, name in our_processes().items():
            if name == 'module_emulator':
                for task in Path(f'/proc/{pid}/task').iterdir():    # each thread
                    os.setpriority(os.PRIO_PROCESS, int(task.name), EMULATOR_NICENESS)
        stack.wait_for_log('gait_node', rf'gait_node: {N_JOINTS} joints', STARTUP_S)
        stack.wait_for_log('energy_monitor', r'energy_monitor: window', STARTUP_S)
        stack.wait_for_log('module_emulator', rf'module_emulator: {len(NODE_IDS)} modules',
                           STARTUP_S)
        for node in NODE_IDS:
            stack.wait_for_log('bridge_node', rf'module {node} \(\w+\) reporting', STARTUP_S)
        stack.pids = our_processes()
        yield stack
    finally:
        if starter.proc.poll() is None:
            starter.stop(timeout=STOP_S)
        for pid in our_processes():        # nothing of ours outlives the module
            os.kill(pid, signal.SIGKILL)


class Probe(StackProbe):
    """What the test's ROS node sees: joint states, the gait's trajectory, diagnostics."""

    def __init__(self, ros_node, stack: Stack):
        def starter_alive(what: str) -> None:
            assert stack.starter.proc.poll() is None, \
                f'the starter ended while waiting for {what}{stack.log_tails()}'

        super().__init__(ros_node, stack.log_tails, WAIT_S, starter_alive)
        self.stack = stack
        self.trajectories = ros_node.collect(
            JointTrajectory, interface.TRAJECTORY_TOPIC,
            qos=QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))

    def call(self, service: str, value: bool):
        return self.node.call(SetBool, service, SetBool.Request(data=value), timeout=WAIT_S)


@pytest.fixture
def probe(ros_node, stack) -> Probe:
    return Probe(ros_node, stack)


def stamp_s(header) -> float:
    return Time.from_msg(header.stamp).nanoseconds * 1e-9


def reference_positions(trajectories, joint_names, times) -> np.ndarray:
    """The gait's positions (len(times) x joints) at ``times`` (s, stamps' clock),
    interpolated between the points of its messages; a message replaces what earlier
    ones said from its first point on (as the bridge takes them)."""
    t_ref: list[float] = []
    q_ref: list[list[float]] = []
    for msg in sorted(trajectories, key=lambda m: stamp_s(m.header)):
        if not msg.points:
            continue
        order = [list(msg.joint_names).index(name) for name in joint_names]
        start = stamp_s(msg.header)
        t_new = [start + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                 for p in msg.points]
        keep = int(np.searchsorted(t_ref, t_new[0]))
        t_ref[keep:] = t_new
        q_ref[keep:] = [[p.positions[k] for k in order] for p in msg.points]
    q = np.array(q_ref)
    return np.column_stack([np.interp(times, t_ref, q[:, j]) for j in range(len(joint_names))])


# -- the tests, in order --------------------------------------------------------------------
def test_all_nine_modules_report_to_the_bridge(stack):
    assert set(stack.pids.values()) >= {*PROCESSES, 'start'}, (stack.pids, stack.log_tails())
    bridge_log = stack.log('bridge_node')
    for node in NODE_IDS:
        assert re.search(rf'module {node} \(\w+\) reporting', bridge_log), node


def test_joint_states_follow_the_gait_after_enabling(stack, probe):
    # The operator's order (docs/on_the_robot.md): modules first, then the wave. The
    # bridge refuses while a module has not reported (or, on the emulated CPU, its
    # heartbeat came late): ask again until it accepts.
    deadline = time.monotonic() + WAIT_S
    while not (answer := probe.call('/bridge_node/enable', True)).success:
        assert time.monotonic() < deadline, f'{answer.message}{stack.log_tails()}'
        seen = len(probe.joint_states)
        probe.node.spin_until(lambda seen=seen: len(probe.joint_states) > seen + 5, 10.0)
    answer = probe.call('/gait_node/enable', True)
    assert answer.success, answer.message
    enabled = time.time()

    # One gait period of joint states after the ramp-in.
    window_start = enabled + DESCRIPTION.gait.ramp_time

    def window():
        return [m for m in probe.joint_states if stamp_s(m.header) >= window_start]
    probe.wait(lambda: (w := window()) and stamp_s(w[-1].header) - stamp_s(w[0].header)
               >= FOLLOW_WINDOW_S, f'{FOLLOW_WINDOW_S:.1f} s of joint states after the ramp',
               timeout=WAIT_S + FOLLOW_WINDOW_S)
    states = window()
    for msg in states:
        assert list(msg.name) == JOINT_NAMES
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == N_JOINTS
        assert np.all(np.isfinite([msg.position, msg.velocity, msg.effort]))
    times = np.array([stamp_s(m.header) for m in states])
    positions = np.array([m.position for m in states])
    swing = np.ptp(positions, axis=0)
    assert np.all(swing > MIN_SWING), f'joints do not swing: {swing}{stack.log_tails()}'
    assert np.max(np.abs(positions)) < 2 * GAIT_ALPHA + 0.2
    # They follow the gait: in phase with its trajectory at the states' stamps.
    reference = reference_positions(probe.trajectories, JOINT_NAMES, times)
    correlation = [np.corrcoef(positions[:, j], reference[:, j])[0, 1] for j in range(N_JOINTS)]
    print(f'{len(states)} joint states over {times[-1] - times[0]:.1f} s; swing {swing.round(2)} '
          f'rad; correlation with the gait {np.round(correlation, 3)}; RMS error '
          f'{np.sqrt(np.mean((positions - reference) ** 2, axis=0)).round(3)} rad')
    assert min(correlation) > MIN_CORRELATION, correlation

    # All nine modules, the head (no joint) included, report OK and ENABLED to the bridge.
    for name in ('bridge_node: bridge', f'bridge_node: module {NODE_IDS[-1]} (head)'):
        probe.wait_for_new_diagnostics(name)
    for k, node in enumerate(NODE_IDS):
        label = f'module {node} ({JOINT_NAMES[k]})' if k < N_JOINTS else f'module {node} (head)'
        status = probe.statuses[f'bridge_node: {label}']
        assert status.level == DiagnosticStatus.OK, (label, status.message)
        assert probe.values(f'bridge_node: {label}')['state'] == 'ENABLED', label
    assert probe.values('bridge_node: bridge')['state'] == 'enabled'


def test_energy_monitor_publishes_a_finite_input_power(stack, probe):
    """Over the moving joints of the previous test (the gait stays enabled)."""
    probe.statuses.pop(MONITOR_STATUS, None)

    def power():
        return float(probe.values(MONITOR_STATUS)['power_in'])
    probe.wait(lambda: MONITOR_STATUS in probe.statuses, f'a new {MONITOR_STATUS!r}')
    values = probe.values(MONITOR_STATUS)
    assert math.isfinite(power()), values
    assert float(values['duration_s']) > 0 and int(values['samples']) > 0, values
    print(f'energy monitor: P_in {power():.3f} W over {float(values["duration_s"]):.1f} s, '
          f'{probe.statuses[MONITOR_STATUS].message}')


def test_sigint_to_the_starter_ends_every_process(stack):
    """Last: Ctrl-C stops the stack, every node cleanly, nothing left."""
    assert stack.starter.proc.poll() is None, stack.log_tails()
    stack.starter.proc.send_signal(signal.SIGINT)
    code = stack.starter.wait_exit(STOP_S)
    assert code is not None, f'the starter did not end within {STOP_S} s{stack.log_tails()}'
    output = stack.starter.output()
    assert 'start: SIGINT: stopping' in output, stack.log_tails()
    # 0: every node exited with 0 on its first signal (else "not a clean exit", 1).
    assert code == 0, f'exit code {code}{stack.log_tails()}'
    assert 'not a clean exit' not in output, stack.log_tails()
    alive = {pid: name for pid, name in stack.pids.items() if Path(f'/proc/{pid}').exists()
             and pid in our_processes()}
    assert not alive, f'still running after the starter ended: {alive}'
    assert not our_processes(), our_processes()
