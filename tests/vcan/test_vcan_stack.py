"""The hardware stack as separate processes on real SocketCAN: vcan0 inside the VM.

``module_emulator`` and ``bridge_node`` talk over vcan0 (python-can's socketcan
interface), ``gait_node`` feeds the bridge serpenoid trajectories, ``candump``
(can-utils, a peer nobody here wrote) records the bus and ``cansend`` injects
frames. The log is decoded with cantools straight from the DBC.

Under software emulation a node takes 15-30 s to start, so the stack is started
once for this module and the tests run in file order, the destructive one
(killing the bridge) last. Rates are lowered for the emulated CPU (one TCG vCPU
runs about 50x slower than the host): a 10 Hz control loop and a 2 Hz gait,
with feedback, command and firmware watchdog timeouts to match.
"""
from __future__ import annotations

import io
import os
import signal
import subprocess
import time
import weakref
from dataclasses import dataclass

import can
import cantools
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from scipy.optimize import minimize_scalar
from stack_probe import StackProbe
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description
from snake_gait.core import SerpenoidParams, serpenoid
from snake_hw_bridge.core import protocol as proto

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

DESCRIPTION = load_description()
N_JOINTS = DESCRIPTION.n_joints
NODE_IDS = DESCRIPTION.can.node_ids
SERVO_NODE_IDS = NODE_IDS[:N_JOINTS]
DB = cantools.database.load_file(str(proto.DBC_PATH))
CHANNEL = 'vcan0'
BUS = {'interface': 'socketcan', 'channel': CHANNEL}

CONTROL_RATE_HZ = 10.0
DIAGNOSTICS = {'diagnostics_period_s': 1.0}
# s, the emulated firmware's watchdog. The real one is 0.1 s
# (protocol.FIRMWARE_WATCHDOG_TIMEOUT_S), but a Python emulator on one emulated
# CPU answers its 50 heartbeats a second up to several 100 ms late; the 0.1 s
# figure is checked by the back-to-back suite on vcan0 (test_vcan_back2back.py).
EMULATOR_WATCHDOG_S = 2.0
# The firmware's sub-step, tick and STATUS period are 0.5 ms, 10 ms and 0.1 s; at those
# the emulator took 60-90 % of an emulated CPU with the bridge disabled (py-spy: the
# servo integration on the 100 Hz tick, and 90 STATUS frames a second that the bridge
# decodes too). 10 ms sub-steps (backward Euler, stable at any step; the gait is slow),
# a 50 ms tick and a 0.5 s STATUS period leave the emulated CPUs to the stack.
EMULATOR_STATUS_PERIOD_S = 0.5
EMULATOR_TICK_PERIOD_S = 0.05
EMULATOR_PARAMS = {**BUS, **DIAGNOSTICS, 'watchdog_timeout_s': EMULATOR_WATCHDOG_S,
                   'servo_substep_s': 1e-2, 'tick_period_s': EMULATOR_TICK_PERIOD_S,
                   'status_period_s': EMULATOR_STATUS_PERIOD_S}
BRIDGE_PARAMS = {**BUS, **DIAGNOSTICS, 'control_rate_hz': CONTROL_RATE_HZ, 'auto_enable': False,
                 'feedback_timeout_cycles': 50, 'status_timeout_s': 5.0,
                 'command_timeout_s': 8.0, 'disable_timeout_s': 16.0}
# A slow, small gait: peak joint velocity 2*alpha*omega = 0.6 rad/s, so 150 ms of
# send jitter (seen under TCG) moves a setpoint by at most 0.09 rad.
GAIT = SerpenoidParams(alpha=0.3, beta=0.8, gamma=0.0, omega=1.0)
# Messages at 2 Hz cover 8 s (points 0.2 s apart): the emulated CPU has held the gait
# node off for seconds, and a 3 s horizon then ran out and the bridge held a pose in
# the middle of the decoding window. The bridge's command timeout is as long.
GAIT_PARAMS = {'alpha': GAIT.alpha, 'beta': GAIT.beta, 'gamma': GAIT.gamma,
               'omega': GAIT.omega, 'rate_hz': 2.0, 'horizon_s': 8.0, 'horizon_points': 41}
# The emulated modules stand for microcontrollers of their own: they get the emulated
# CPUs first (the guest runs as root). With all at niceness 0 the emulator answered up
# to 0.9 s late while a test's probe node was being discovered. The host side (bridge,
# gait) stays at 0: at 5 the gait node starved on a loaded host and the bridge held.
EMULATOR_NICENESS = -10
HOST_SIDE_NICENESS = 0
STARTUP_S = 300.0     # s, deadline for a node to start (15-30 s when the host is quiet)
WAIT_S = 60.0         # s, deadline for conditions that hold within a second on the host
SETPOINT_WINDOW_S = 4.0    # s of enabled setpoints the decoding test fits
# Far below what a wrong joint order (phase off by beta = 0.8 rad: ~0.5 rad),
# sign (1.2 rad) or scale would give: the bridge's interpolation between the gait's
# points 0.2 s apart (~3e-3) plus DBC resolution 1e-4.
SHAPE_TOLERANCE = 0.01             # rad
SHAPE_VELOCITY_TOLERANCE = 0.02    # rad/s
# rad: a setpoint step this close to the bridge's step bound is the bound (DBC
# resolution 1e-4 rad on both setpoints).
SLEW_RESOLUTION = 5e-4
# s, how far a fitted sampling instant may sit outside the interval the bridge's cycle
# can have sampled in: serpenoid time fit (xatol 1e-4 s) plus interpolation between
# the gait's points (~3e-3 rad at 0.6 rad/s, 5 ms). Not a scheduling bound.
INSTANT_FIT_TOLERANCE_S = 0.03
FIT_GRID_POINTS = 129    # the per-SYNC instant's first search: 49 ms apart at omega 1 rad/s
# s, the least slack allowed for the emulator's timer running late; the test adds the
# lateness it measures on the bus in the same run (see measured_status_lateness).
SCHEDULING_SLACK_S = 0.25


# -- the bus log ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Logged:
    timestamp: float     # s, kernel receive time (candump -L)
    name: str            # DBC message name
    signals: dict        # cantools-decoded, raw enum values


# candump process -> (characters of its output decoded so far, the frames decoded).
# Decoding is incremental: the tests poll the log, and re-decoding all of it on every
# poll took seconds of the emulated CPU that the modules' emulator needs.
_decoded_logs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def bus_log(candump, since: float = 0.0) -> list[Logged]:
    """The frames candump has printed so far (at or after ``since``), decoded from the DBC."""
    done, frames = _decoded_logs.get(candump, (0, []))
    text = candump.output()
    complete = text.rfind('\n', done) + 1      # whole lines only
    for msg in can.CanutilsLogReader(io.StringIO(text[done:complete])):
        if msg.is_error_frame:
            continue
        try:
            message = DB.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            continue       # the frames the tests inject on purpose
        if len(msg.data) != message.length:
            continue
        frames.append(Logged(msg.timestamp, message.name,
                             message.decode(msg.data, decode_choices=False)))
    _decoded_logs[candump] = (max(done, complete), frames)
    return [f for f in frames if f.timestamp >= since]


def setpoints_per_sync(frames: list[Logged]):
    """(SYNC times s, SYNC counters, q rad, dq rad/s) of every complete set of SETPOINT frames."""
    times, counters, q, dq = [], [], [], []
    pending = {}
    for frame in frames:
        if frame.name.startswith('SETPOINT_'):
            pending[frame.name] = frame.signals
        elif frame.name == 'SYNC':
            if len(pending) == len(proto.SETPOINT_IDS):
                values = {k: v for signals in pending.values() for k, v in signals.items()}
                times.append(frame.timestamp)
                counters.append(frame.signals['SYNC_COUNTER'])
                q.append([values[f'JOINT_{j}_POSITION'] for j in range(1, N_JOINTS + 1)])
                dq.append([values[f'JOINT_{j}_VELOCITY'] for j in range(1, N_JOINTS + 1)])
            pending = {}
    return np.array(times), np.array(counters), np.array(q), np.array(dq)


def window_report(frames: list[Logged], times, errors, gait_messages) -> str:
    """For failure messages: per SYNC (s from the first) its worst joint error and the
    gap since the previous SYNC, every frame in the window that is not periodic traffic
    (an ENABLE or a state change explains a ramp off the gait), and when the gait's
    messages arrived (a starved gait node lets the trajectory run out)."""
    t0 = times[0]
    rows = [f'{t - t0:7.3f} s gap {gap:.3f} s err {e:.4f}'
            for t, gap, e in zip(times, np.diff(times, prepend=t0), errors.max(axis=1))]
    periodic = ('SETPOINT_', 'SYNC', 'FEEDBACK_', 'HOST_HEARTBEAT', 'STATUS_')
    other = [f'{f.timestamp - t0:7.3f} s {f.name} {f.signals}' for f in frames
             if not f.name.startswith(periodic)]
    states = sorted({(f.name, f.signals['STATE']) for f in frames if f.name.startswith('STATUS_')})
    arrivals = [f'{arrival - t0:7.3f} s, stamped {arrival - stamp:.3f} s before'
                for arrival, stamp in gait_messages if arrival > t0 - 10.0]
    return '\n'.join(['per SYNC:', *rows, 'other frames:', *other, f'STATUS states: {states}',
                      'gait messages:', *arrivals])


def fit_gait_time_offset(times, q_sent, params: SerpenoidParams) -> float:
    """s added to ``times`` that best matches serpenoid(times + offset) to ``q_sent``.

    The gait's phase origin is its own; one offset for all joints and samples.
    A grid over one period finds the basin, scipy refines it.
    """
    def cost(offset):
        q, _, _ = serpenoid(times + offset, params, N_JOINTS)
        return float(np.sum((q - q_sent) ** 2))

    grid = np.linspace(0.0, params.period, 241)
    best = grid[int(np.argmin([cost(t) for t in grid]))]
    step = grid[1] - grid[0]
    return minimize_scalar(cost, bounds=(best - step, best + step), method='bounded').x


def fit_gait_instants(nominal, q_sent, params: SerpenoidParams):
    """Per sample, the serpenoid time within half a gait period of ``nominal`` whose joint
    angles best match that sample's ``q_sent`` row (a travelling wave: one such time per
    period). Searched on a grid first, then refined: a cycle preempted between sampling
    and its SYNC (over a second on a starved emulated CPU) sampled far from ``nominal``,
    beyond the reach of a local search around it."""
    half_period = np.pi / params.omega
    grid = np.linspace(-half_period, half_period, FIT_GRID_POINTS)
    step = grid[1] - grid[0]

    def fit(t_nominal, q_row):
        def cost(t):
            return float(np.sum((serpenoid(np.array([t]), params, N_JOINTS)[0][0] - q_row) ** 2))
        coarse = serpenoid(t_nominal + grid, params, N_JOINTS)[0]
        best = t_nominal + grid[np.argmin(np.sum((coarse - q_row) ** 2, axis=1))]
        return minimize_scalar(cost, bounds=(best - step, best + step), method='bounded',
                               options={'xatol': 1e-4}).x
    return np.array([fit(t, row) for t, row in zip(nominal, q_sent)])


def status_states(frames: list[Logged], node: int):
    """(time s, ModuleState) of every STATUS_n frame of module ``node``."""
    return [(f.timestamp, proto.ModuleState(f.signals['STATE']))
            for f in frames if f.name == f'STATUS_{node}']


def measured_status_lateness(frames: list[Logged]) -> float:
    """s, how late the emulator's periodic STATUS ran in ``frames``: the longest gap between
    one module's STATUS frames beyond the period (the emulated CPU's scheduling delay,
    measured on the bus in the same run instead of assumed for the slowest host)."""
    gaps = [np.max(np.diff(times)) for node in NODE_IDS
            if len(times := [t for t, _ in status_states(frames, node)]) > 1]
    return max(0.0, max(gaps, default=0.0) - EMULATOR_STATUS_PERIOD_S)


def cansend(frame: str) -> None:
    subprocess.run(['cansend', CHANNEL, frame], check=True, timeout=30)


def encoded(name: str, signals: dict) -> str:
    """``cansend`` text of DBC message ``name`` with ``signals`` (encoded by cantools)."""
    message = DB.get_message_by_name(name)
    return f'{message.frame_id:03X}#{message.encode(signals).hex().upper()}'


# -- the stack ------------------------------------------------------------------------------
@dataclass
class Stack:
    candump: object
    emulator: object
    bridge: object
    gait: object

    def log_tails(self, lines: int = 25) -> str:
        """The last lines each node printed, for failure messages."""
        return ''.join(f'\n--- {name} ---\n' + ''.join(
            getattr(self, name).output().splitlines(True)[-lines:])
            for name in ('emulator', 'bridge', 'gait'))


@pytest.fixture(scope='module')
def stack(root_conftest, vcan_ros_settings):
    """candump, module_emulator, bridge_node (auto_enable off) and gait_node, all up."""
    root = root_conftest
    env = {**os.environ, **vcan_ros_settings}

    def launch(package, executable, params, niceness):
        ros_args = [a for k, v in params.items() for a in ('-p', f'{k}:={root.format_parameter(v)}')]
        # No /rosout or log-file output: on the emulated CPU each log call took ~70 ms
        # (the emulator's nine 'watchdog stop' lines held up its firmware tick by 0.6 s).
        command = [str(root.installed_executable(package, executable)), '--ros-args', *ros_args,
                   '--disable-rosout-logs', '--disable-external-lib-logs']
        process = root.NodeProcess(command, env)
        os.setpriority(os.PRIO_PROCESS, process.proc.pid, niceness)
        return process

    # stdbuf: candump's stdout is a pipe, which stdio would buffer in 4 KiB blocks.
    processes = [root.NodeProcess(['stdbuf', '-oL', 'candump', '-L', CHANNEL], env)]
    try:
        processes.append(launch('snake_hw_bridge', 'module_emulator', EMULATOR_PARAMS,
                                EMULATOR_NICENESS))
        processes.append(launch('snake_hw_bridge', 'bridge_node', BRIDGE_PARAMS,
                                HOST_SIDE_NICENESS))
        processes.append(launch('snake_gait', 'gait_node', GAIT_PARAMS, HOST_SIDE_NICENESS))
        candump, emulator, bridge, gait = processes
        emulator.wait_for_output(rf'module_emulator: {len(NODE_IDS)} modules', STARTUP_S)
        gait.wait_for_output(rf'gait_node: {N_JOINTS} joints', STARTUP_S)
        for node in NODE_IDS:
            bridge.wait_for_output(rf'module {node} \(\w+\) reporting', STARTUP_S)
        yield Stack(candump, emulator, bridge, gait)
    finally:
        for process in reversed(processes):
            process.stop()


class Probe(StackProbe):
    """What the test's ROS node sees: joint states, the latest diagnostics, and when
    the gait's messages arrived."""

    def __init__(self, ros_node, stack: Stack):
        super().__init__(ros_node, stack.log_tails, WAIT_S)
        self.stack = stack
        # (arrival s, header stamp s) of each gait message, for failure messages.
        self.gait_messages: list[tuple[float, float]] = []
        ros_node.create_subscription(
            JointTrajectory, interface.TRAJECTORY_TOPIC, lambda msg: self.gait_messages.append(
                (time.time(), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)), 10)

    def emulated_states(self) -> set:
        """The states the emulated modules report (None: not heard from yet)."""
        statuses = [self.statuses.get(f'module_emulator: module {n}') for n in NODE_IDS]
        return {s.message if s else None for s in statuses}

    def bridge_state(self) -> str | None:
        """The bridge's state ('enabled', 'fault', ...; None: not heard from yet)."""
        status = self.statuses.get('bridge_node: bridge')
        return {kv.key: kv.value for kv in status.values}['state'] if status else None

    def call(self, srv_type, service: str, request):
        return self.node.call(srv_type, service, request, timeout=WAIT_S)


@pytest.fixture
def probe(ros_node, stack) -> Probe:
    return Probe(ros_node, stack)


@pytest.fixture
def enabled(stack, probe) -> Stack:
    """The stack with every emulated module ENABLED (enabled again after earlier tests)."""
    def all_enabled():
        return (probe.emulated_states() == {proto.ModuleState.ENABLED.name}
                and probe.bridge_state() == 'enabled')

    deadline = time.monotonic() + WAIT_S
    while not all_enabled():
        # Enabling may be refused while the emulated CPU lags (a module sees no fresh
        # heartbeat); the operator's answer, and ours, is to enable again.
        response = probe.call(SetBool, '/bridge_node/enable', SetBool.Request(data=True))
        probe.node.spin_until(all_enabled, 5.0)
        assert time.monotonic() < deadline, (
            f'modules not enabled: {probe.emulated_states()}, last answer '
            f'{response.message!r}{stack.log_tails()}')
    return stack


# -- the tests, in order --------------------------------------------------------------------
def test_joint_states_come_back_for_all_nine_modules(enabled, probe):
    # Twenty joint states from now on, with every module enabled: those of the fixture's
    # enabling (refused, faulted, enabled again while the emulated CPU lagged) are not
    # the gait. A module disabled mid-move coasts limp: 0.16 rad past where it was at the
    # 6 rad/s velocity limit (J/b = 27 ms); CI once saw 0.75 rad among them.
    first = len(probe.joint_states)
    probe.wait(lambda: len(probe.joint_states) >= first + 20, '20 joint states')
    names = list(DESCRIPTION.joint_names)
    recent = probe.joint_states[-20:]
    for msg in recent:
        assert list(msg.name) == names
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == N_JOINTS
        assert np.all(np.isfinite([msg.position, msg.velocity, msg.effort]))
    positions = np.array([m.position for m in recent])
    # The joints follow the gait: all of them move, none beyond its amplitude.
    assert np.all(np.ptp(positions, axis=0) > 0.05), (
        f'{positions}\n{probe.values("bridge_node: bridge")}{enabled.log_tails()}')
    assert np.max(np.abs(positions)) < GAIT.joint_amplitude + 0.1

    # All nine modules, the head (no joint) included, report to the bridge and are OK.
    probe.wait_for_new_diagnostics('bridge_node: bridge')
    probe.wait_for_new_diagnostics(f'bridge_node: module {NODE_IDS[-1]} (head)')
    for k, node in enumerate(NODE_IDS):
        label = f'module {node} ({names[k]})' if k < N_JOINTS else f'module {node} (head)'
        status = probe.statuses[f'bridge_node: {label}']
        assert status.level == DiagnosticStatus.OK, (label, status.message)
        assert probe.values(f'bridge_node: {label}')['state'] == 'ENABLED'
    assert probe.bridge_state() == 'enabled'


def test_candump_log_decodes_to_the_gait_setpoints(enabled, probe):
    # The fixture may just have enabled the bridge again, which drops its trajectory
    # until the gait's next message (2 Hz here) and ramps to it: the window starts
    # after two gait messages, in steady following.
    start = time.time() + 2.0 / GAIT_PARAMS['rate_hz']
    probe.wait(lambda: len(setpoints_per_sync(bus_log(enabled.candump, start))[0])
               >= SETPOINT_WINDOW_S * CONTROL_RATE_HZ, f'{SETPOINT_WINDOW_S} s of setpoints')
    frames = bus_log(enabled.candump, start)
    times, counters, q_sent, dq_sent = setpoints_per_sync(frames)

    # Every control cycle: four SETPOINT frames, then SYNC with the next counter.
    assert np.all(np.diff(counters) % 256 == 1), counters
    # The setpoints are the gait's serpenoid (joint order, sign, scale, phase lag
    # beta and velocity feed-forward), up to one time offset for its phase origin.
    # Each SYNC's eight setpoints are the serpenoid at one instant, to interpolation
    # and DBC resolution; that instant follows the SYNC's time on the bus up to the
    # bridge's send delay (sampled, then preempted on the emulated CPU).
    # A cycle that runs late (SYNC gaps of 1-2 s under TCG) finds the gait further on
    # than the bridge's step bound (velocity limit x period: 0.6 rad at 10 Hz) allows:
    # its setpoints slew toward the gait at that bound, as documented, and are no
    # serpenoid instant. Those rows are known by the bound itself (a joint stepped by
    # it); every other row must be the gait, and they must be most of the window.
    step_bound = DESCRIPTION.limits.velocity / CONTROL_RATE_HZ
    steps = np.abs(np.diff(q_sent, axis=0)).max(axis=1)
    following = np.concatenate(([False], steps < step_bound - SLEW_RESOLUTION))
    t0 = times[0]
    offset = fit_gait_time_offset(times[following] - t0, q_sent[following], GAIT)
    nominal = times - t0 + offset
    instants = fit_gait_instants(nominal, q_sent, GAIT)
    q, dq, _ = serpenoid(instants, GAIT, N_JOINTS)
    q_error, dq_error = np.abs(q_sent - q), np.abs(dq_sent - dq)
    assert following.sum() >= 0.5 * len(times), (
        f'{following.sum()} of {len(times)} cycles follow the gait, the rest slew\n'
        f'{window_report(frames, times, q_error, probe.gait_messages)}{enabled.log_tails()}')
    q_error[~following], dq_error[~following] = 0.0, 0.0
    # A str message: pytest shortens the repr of anything else.
    assert q_error.max() < SHAPE_TOLERANCE, (
        f'{q_error.max(axis=0)}\n{window_report(frames, times, q_error, probe.gait_messages)}'
        f'{enabled.log_tails()}')
    assert dq_error.max() < SHAPE_VELOCITY_TOLERANCE, (
        f'{dq_error.max(axis=0)}\n{window_report(frames, times, dq_error, probe.gait_messages)}'
        f'{enabled.log_tails()}')
    # When each cycle sampled, checked by causality rather than a time bound (the
    # emulated CPU's speed varies 2x between hosts): the bridge samples after sending the
    # previous cycle's SYNC and before its own, so one clock offset c must put every
    # instant k in (SYNC[k-1], SYNC[k]]. A wrong time base or a stale sample breaks it.
    delay = times - t0 - instants        # SYNC time minus sampling instant, less c
    earliest_c = np.max(-delay[following])                # sampled at or before its SYNC
    latest_c = np.min((np.diff(times) - delay[1:])[following[1:]])   # ... after the previous
    assert earliest_c < latest_c + INSTANT_FIT_TOLERANCE_S, (
        f'no clock offset puts every sample between its SYNCs: {earliest_c:.3f} > '
        f'{latest_c:.3f} s; SYNC gaps up to {np.max(np.diff(times)):.3f} s')
    assert np.all(np.diff(instants[following]) > -INSTANT_FIT_TOLERANCE_S), np.diff(instants)
    assert np.ptp(q_sent, axis=0).min() > GAIT.joint_amplitude    # over 4 s at 1 rad/s

    # Every servo module answers the SYNCs with FEEDBACK echoing the counter.
    for node in SERVO_NODE_IDS:
        echoes = {f.signals['SYNC_ECHO'] for f in frames if f.name == f'FEEDBACK_{node}'}
        assert len(echoes & set(counters)) >= 0.8 * len(counters), (node, sorted(echoes))


def test_malformed_frames_are_reported_and_ignored(enabled, probe):
    bus = 'bridge_node: can bus'
    probe.wait_for_new_diagnostics(bus)
    before = probe.values(bus)
    cansend(f'{proto.feedback_id(3):03X}#0102')     # FEEDBACK_3 is 8 bytes, not 2
    cansend('7F0#DEADBEEF')                         # no such id in the DBC

    def counted():
        values = probe.values(bus)
        return (int(values['rx_wrong_length']) > int(before['rx_wrong_length'])
                and int(values['rx_unknown_id']) > int(before['rx_unknown_id']))
    probe.wait(counted, 'malformed frames counted')
    assert int(probe.values(bus)['rx_wrong_length']) == int(before['rx_wrong_length']) + 1
    assert int(probe.values(bus)['rx_unknown_id']) == int(before['rx_unknown_id']) + 1
    status = probe.statuses[bus]      # the message that counted them warns about them
    assert status.level == DiagnosticStatus.WARN and 'malformed' in status.message, status
    # Nothing else changed: the bridge runs on, enabled, publishing joint states.
    received = len(probe.joint_states)
    probe.wait(lambda: len(probe.joint_states) >= received + 5, 'joint states go on')
    assert enabled.bridge.proc.poll() is None
    assert probe.bridge_state() == 'enabled'


def test_fault_frame_is_reported_and_stops_the_robot(enabled, probe):
    node, joint = SERVO_NODE_IDS[3], DESCRIPTION.joint_names[3]
    cansend(encoded(f'STATUS_{node}', {
        'BUS_VOLTAGE': 24.0, 'TEMPERATURE': 30.0,
        'FAULT_CODE': int(proto.FaultCode.OVERCURRENT), 'STATE': int(proto.ModuleState.FAULT)}))
    bridge = 'bridge_node: bridge'
    probe.wait(lambda: probe.bridge_state() == 'fault', 'bridge in fault')
    assert probe.statuses[bridge].level == DiagnosticStatus.ERROR
    assert f'module {node} ({joint}) fault OVERCURRENT' in probe.values(bridge)['reason']
    enabled.bridge.wait_for_output(rf'module {node} \({joint}\) fault OVERCURRENT', WAIT_S)
    # The bridge disabled every module (ENABLE 0) and stays up.
    probe.wait(lambda: probe.emulated_states() == {proto.ModuleState.DISABLED.name},
               'emulated modules disabled')
    assert enabled.bridge.proc.poll() is None


def test_emergency_stop_reaches_all_modules(enabled, probe):
    requested = time.time()
    response = probe.call(Trigger, '/bridge_node/emergency_stop', Trigger.Request())
    assert response.success, response.message
    probe.wait(lambda: probe.emulated_states() == {proto.ModuleState.ESTOP.name},
               'every emulated module in ESTOP')
    for node in NODE_IDS:
        enabled.emulator.wait_for_output(rf'module {node} e-stop', WAIT_S)

    def stopped_on_the_bus():
        frames = bus_log(enabled.candump, requested)
        return all(any(s is proto.ModuleState.ESTOP for _, s in status_states(frames, n))
                   for n in NODE_IDS)
    probe.wait(stopped_on_the_bus, 'STATUS frames in ESTOP from every module')
    frames = bus_log(enabled.candump, requested)
    estops = [f for f in frames if f.name == 'ESTOP']
    assert estops and estops[0].signals['ESTOP_SOURCE'] == proto.EstopSource.OPERATOR
    first_stop = min(t for n in NODE_IDS for t, s in status_states(frames, n)
                     if s is proto.ModuleState.ESTOP)
    assert estops[0].timestamp <= first_stop
    # The bridge's own report follows with its next /diagnostics (1 s period here).
    probe.wait(lambda: probe.bridge_state() == 'estop', 'the bridge reporting estop')


def test_killing_the_bridge_stops_the_modules_on_their_watchdog(enabled, probe):
    """Last: the bridge dies without a safe stop, the modules' firmware watchdog acts."""
    killed = time.time()
    enabled.bridge.proc.send_signal(signal.SIGKILL)
    enabled.bridge.proc.wait(WAIT_S)
    for node in NODE_IDS:
        enabled.emulator.wait_for_output(rf'module {node} watchdog stop', WAIT_S)

    # The stop shows on the bus with the STATUS frame each module sends on the change.
    def stopped_on_the_bus():
        frames = bus_log(enabled.candump, killed - 1.0)
        return all(any(s is proto.ModuleState.WATCHDOG_STOP for _, s in status_states(frames, n))
                   for n in NODE_IDS)
    probe.wait(stopped_on_the_bus, 'STATUS frames in WATCHDOG_STOP from every module')
    frames = bus_log(enabled.candump, killed - 1.0)
    last_heartbeat = max(f.timestamp for f in frames if f.name == 'HOST_HEARTBEAT')
    before_kill = [f for f in bus_log(enabled.candump) if f.timestamp < killed]
    slack = max(SCHEDULING_SLACK_S, measured_status_lateness(before_kill))
    assert last_heartbeat <= killed + proto.HEARTBEAT_PERIOD_S + slack
    # SIGKILL: no safe stop from the bridge, so no ENABLE 0 after its last heartbeat.
    assert not [f for f in frames if f.name == 'ENABLE' and f.timestamp > last_heartbeat - 0.1]
    logged = [line for line in enabled.emulator.output().splitlines() if 'watchdog stop' in line]
    delays = {}
    for node in NODE_IDS:
        states = status_states(frames, node)
        stopped = min(t for t, s in states if s is proto.ModuleState.WATCHDOG_STOP)
        # Not before the watchdog timeout: the module still reported ENABLED until then.
        assert stopped >= last_heartbeat + EMULATOR_WATCHDOG_S, (node, states)
        delays[node] = stopped - killed
    # The documented bound (last heartbeat up to one period old, the watchdog
    # timeout, one firmware tick) with this emulator's timeout and tick, plus the
    # emulated CPU's delay as measured above. The STATUS frame goes out with the change.
    bound = (proto.HEARTBEAT_PERIOD_S + EMULATOR_WATCHDOG_S + EMULATOR_TICK_PERIOD_S + slack)
    print(f'watchdog stops on the bus {min(delays.values()):.3f}..'
          f'{max(delays.values()):.3f} s after SIGKILL (bound {bound:.3f} s)')
    print(f'SIGKILL at {killed:.3f}; last heartbeat {last_heartbeat:.3f}', *logged, sep='\n')
    assert max(delays.values()) <= bound, delays
