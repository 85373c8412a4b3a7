"""Bridge core and module emulator back to back on one CAN bus, in one process.

:class:`BridgeBackToBack` is the suite; its bus is the class attributes
``INTERFACE``/``CHANNEL``/``BITRATE``. Here it runs on python-can's ``virtual``
bus (:class:`TestBridgeBackToBackVirtual`); the vcan VM re-runs it on SocketCAN
by subclassing with ``INTERFACE = 'socketcan'`` and ``CHANNEL = 'vcan0'``
(like python-can's test/back2back_test.py), the tests marked ``kernel_can`` only. A
monitor bus records every frame;
the test decodes them with cantools from the DBC, not with the code under test.

Durations are written for this machine; ``TIME_SCALE`` stretches all of them
(control period, timeouts, waits, run lengths, the gait's time axis) for a bus
on a much slower CPU: the vcan VM's software-emulated one runs a bridge plus
emulator cycle in ~65 ms instead of ~1 ms. What the kernel times stays as it is
(the 20 ms BCM heartbeat, the emulator's 0.1 s STATUS period).
"""
from __future__ import annotations

import dataclasses
import errno
import math
import time

import can
import cantools
import numpy as np
import pytest

from snake_description.description import load_description
from snake_energy.core.figures import interval_work
from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator, stream_first_points
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeSettings, BridgeState
from snake_hw_bridge.core.canbus import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, BusConfig
from snake_hw_bridge.core.diagnostics import Level
from snake_hw_bridge.core.emulator import FaultInjection
from snake_hw_bridge.core.loopback import LoopbackRig, virtual_config
from snake_hw_bridge.core.servo_model import ServoParams
from snake_hw_bridge.core.trajectory import SetpointLimiter, TrajectoryRejected, step_dt

# The rig runs on the wall clock, its heartbeat and both cores' Notifiers on threads.
pytestmark = pytest.mark.real_time
DESCRIPTION = load_description()
NAMES = DESCRIPTION.joint_names
N_JOINTS = DESCRIPTION.n_joints
DB = cantools.database.load_file(str(proto.DBC_PATH))
# Short command timeouts keep the suite fast; feedback timeouts are long enough that a
# loaded machine (2 cores shared) does not make modules stale by accident. Unscaled.
FAST = BridgeSettings(command_timeout_s=0.1, disable_timeout_s=0.3, feedback_timeout_cycles=40,
                      status_timeout_s=2.0)
PATIENT = BridgeSettings(feedback_timeout_cycles=100, status_timeout_s=2.0)
# One trajectory followed for a number of cycles, however long a loaded machine takes.
STREAMING = dataclasses.replace(PATIENT, command_timeout_s=5.0, disable_timeout_s=10.0)
WAIT_S = 5.0      # s, deadline (scaled) for conditions that normally hold within a few cycles;
                  # times the VM's TIME_SCALE (>= 30) it stays inside pytest's 300 s timeout,
                  # so a failure shows its message (rig_summary) instead of a timeout
# The tests whose outcome the kernel's CAN stack decides on SocketCAN: the frames through
# its sockets, the heartbeat from its broadcast manager (BCM) and with it the socket's
# end, its error frames. The vcan VM re-runs only these; the rest is the bridge's logic,
# the same on any bus, which the virtual bus proves on the host.
through_the_kernel = pytest.mark.kernel_can
# Python's heartbeat thread can be late by more than the firmware's 100 ms on a loaded
# machine (SocketCAN sends it from the kernel); only the watchdog test keeps 100 ms.
PATIENT_FIRMWARE_S = 1.0


def decoded(frames, name_prefix):
    """(frame, cantools-decoded signals) of the frames whose DBC name starts so."""
    out = []
    for frame in frames:
        if frame.is_error_frame:
            continue
        try:
            message = DB.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            continue
        if message.name.startswith(name_prefix):
            out.append((message.name, DB.decode_message(frame.arbitration_id, frame.data,
                                                        decode_choices=False)))
    return out


def setpoints_by_sync(frames):
    """{SYNC_COUNTER: (q rad, dq rad/s)} of the SETPOINT frames preceding each SYNC, from
    cantools, in bus order."""
    values, result = {}, {}
    for name, signals in decoded(frames, ''):
        if name.startswith('SETPOINT_'):
            values.update(signals)
        elif name == 'SYNC' and values:
            q = [values[f'JOINT_{j}_POSITION'] for j in range(1, N_JOINTS + 1)]
            dq = [values[f'JOINT_{j}_VELOCITY'] for j in range(1, N_JOINTS + 1)]
            result[signals['SYNC_COUNTER']] = (np.array(q), np.array(dq))
            values = {}
    return result


def setpoints_per_sync(frames):
    """[(q rad, dq rad/s)] of the SETPOINT frames preceding each SYNC, in bus order."""
    return list(setpoints_by_sync(frames).values())


def scaled_settings(settings: BridgeSettings, time_scale: float) -> BridgeSettings:
    """``settings`` with the control period and every timeout ``time_scale`` times longer
    (feedback_timeout_cycles counts cycles, so it scales with the period)."""
    return dataclasses.replace(
        settings, control_rate_hz=settings.control_rate_hz / time_scale,
        command_timeout_s=settings.command_timeout_s * time_scale,
        disable_timeout_s=settings.disable_timeout_s * time_scale,
        status_timeout_s=settings.status_timeout_s * time_scale)


def scaled_servo(time_scale: float) -> ServoParams:
    """The emulated servos with their integration sub-step ``time_scale`` times longer
    (backward Euler, stable at any step): at 0.5 ms the integration was two thirds of the
    emulator's work per SYNC (4x the bridge's cycle), and in the VM it fell behind the
    stretched control loop for good."""
    servo = ServoParams.from_description(DESCRIPTION)
    return dataclasses.replace(servo, max_substep_s=servo.max_substep_s * time_scale)


class ScaledRig(LoopbackRig):
    """A LoopbackRig whose ``run_for``/``run_until`` durations are ``time_scale`` times
    longer; ``scaled(s)`` stretches any other duration of a test the same way."""

    def __init__(self, *args, time_scale: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.time_scale = time_scale

    def scaled(self, seconds: float) -> float:
        return seconds * self.time_scale

    def run_until(self, predicate, timeout_s: float) -> bool:
        return super().run_until(predicate, self.scaled(timeout_s))

    def run_for(self, duration_s: float) -> None:
        end = time.monotonic() + self.scaled(duration_s)
        super().run_until(lambda: time.monotonic() >= end, self.scaled(duration_s) + 1.0)


def ramped_gait(duration_s: float, points_per_s: int = 50):
    """(times s, q rad, dq rad/s) of the gait generator starting from straight, as the
    gait node streams it: the paper's shape, slowed to omega = 1 rad/s so that a loaded
    test machine cannot make the emulated servos fall behind."""
    gait = GaitGenerator(N_JOINTS, dataclasses.replace(PAPER_EFFICIENT_GAIT, omega=1.0),
                         position_limit=DESCRIPTION.limits.position, amplitude_rate=1.0,
                         omega_rate=1.0, ramp_time=0.5)
    gait.enable(True)
    return stream_first_points(gait, duration_s, points_per_s)


def tracking_pairs(frames):
    """(measured, commanded) rad arrays, one row per SYNC k that every servo module
    answered: the positions in the FEEDBACK frames echoing k, and the setpoints sent
    with SYNC k-1. Paired by SYNC_ECHO, so a reply arriving after the next SYNC (a slow
    emulator) still pairs with its own cycle."""
    setpoints, answers = setpoints_by_sync(frames), {}
    for name, signals in decoded(frames, 'FEEDBACK_'):
        answers.setdefault(signals['SYNC_ECHO'], {})[int(name.split('_')[1])] = \
            signals['POSITION']
    nodes = DESCRIPTION.can.node_ids[:N_JOINTS]
    rows = [(answers[k], setpoints[(k - 1) % 256][0]) for k in answers
            if len(answers[k]) == N_JOINTS and (k - 1) % 256 in setpoints]
    return (np.array([[a[n] for n in nodes] for a, _ in rows]),
            np.array([c for _, c in rows]))


def wait_for_frame(rig, name, signals, timeout_s=WAIT_S) -> bool:
    """Wait until the monitor sees frame ``name`` with ``signals``, without stepping."""
    deadline = time.monotonic() + rig.scaled(timeout_s)
    while time.monotonic() < deadline:
        if (name, signals) in decoded(rig.monitored(), name):
            return True
        time.sleep(0.001)
    return False


def constant_trajectory(rig, q, duration_s=5.0):
    now = time.monotonic()
    points = [list(q), list(q)]
    rig.bridge.set_trajectory(NAMES, [0.0, rig.scaled(duration_s)], points, [[], []], now, now)


def cycle_durations(rig, cycles: int) -> np.ndarray:
    """s of CPU-and-wall time of each of ``cycles`` unpaced cycles, each after a fresh
    constant trajectory."""
    durations = []
    for _ in range(cycles):
        constant_trajectory(rig, np.zeros(N_JOINTS))
        start = time.perf_counter()
        rig.cycle()
        durations.append(time.perf_counter() - start)
    return np.array(durations)


def rig_summary(rig) -> str:
    """What bridge and emulator say about each other, for a failing assertion's message."""
    bridge, emulator, now = rig.bridge, rig.emulator, time.monotonic()
    modules = [f'{m.label}: stale {m.stale}, heard {now - m.feedback_s:.2f}/'
               f'{now - m.status_s:.2f} s ago (FEEDBACK/STATUS), frames {m.feedback_frames}, '
               f'lag {m.lag_cycles}, state {m.reported_state}' for m in bridge.modules]
    return '\n'.join([
        f'bridge {bridge.state.name} ({bridge.reason}), cycles run {len(rig.cycle_times)}, '
        f'last sync {bridge.last_sync}, rx dropped {bridge.rx.dropped}, '
        f'last rx error {bridge.last_rx_error!r}, bus {bridge.health}',
        f'bridge counts {dict(bridge.counts)}', *modules,
        f'bridge events {list(bridge.events)[-10:]}',
        f'emulator states {dict(emulator.states)}, faults {emulator.faults}, '
        f'last sync {emulator.last_sync}, bus {emulator.health}',
        f'emulator counts {dict(emulator.counts)}',
        f'emulator events {list(emulator.events)[-10:]}'])


def reporting(rig):
    """``rig`` once every module has reported."""
    assert rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), WAIT_S), \
        [m.label for m in rig.bridge.modules if m.stale]
    return rig


class BridgeBackToBack:
    """The suite; subclasses choose the bus."""
    INTERFACE = 'virtual'
    CHANNEL = None              # None: a fresh virtual channel per rig
    BITRATE = 1_000_000
    TIME_SCALE = 1.0            # every duration of the suite times this (see the docstring)

    def bus_config(self) -> BusConfig:
        if self.CHANNEL is None:
            return virtual_config(self.BITRATE)
        return BusConfig(self.INTERFACE, self.CHANNEL, self.BITRATE)

    @pytest.fixture
    def make_rig(self):
        rigs = []

        def make(settings: BridgeSettings = FAST, faults: FaultInjection | None = None,
                 watchdog_timeout_s: float = PATIENT_FIRMWARE_S):
            scale = self.TIME_SCALE
            if faults is not None:
                faults = dataclasses.replace(faults, reply_delay_s=faults.reply_delay_s * scale)
            rig = ScaledRig(self.bus_config(), DESCRIPTION, scaled_settings(settings, scale),
                            faults, watchdog_timeout_s=watchdog_timeout_s * scale,
                            servo=scaled_servo(scale), time_scale=scale)
            rigs.append(rig)
            return rig
        yield make
        for rig in rigs:
            rig.close()

    @pytest.fixture
    def rig(self, make_rig):
        """A rig (short command timeouts) whose modules have all reported once."""
        return reporting(make_rig())

    @pytest.fixture
    def enabled(self, rig):
        """A rig holding the straight pose, enabled."""
        constant_trajectory(rig, np.zeros(N_JOINTS))
        assert rig.bridge.state is BridgeState.ENABLED
        assert rig.run_until(lambda: all(s is proto.ModuleState.ENABLED
                                         for s in rig.emulator.states.values()), WAIT_S)
        return rig

    # -- the data path ------------------------------------------------------------------
    @through_the_kernel
    def test_gait_trajectory_reaches_the_bus_and_feedback_comes_back(self, make_rig):
        rig = reporting(make_rig(STREAMING))
        # The gait keeps its speed (a slower one would need smaller torques than the
        # checks below resolve); it lasts as long as the stretched run.
        times, q, dq = ramped_gait(duration_s=rig.scaled(1.0))
        rig.monitored()
        start = time.monotonic()
        trajectory = rig.bridge.set_trajectory(NAMES, times, q, dq, start, start)
        first_cycle = len(rig.cycle_times)
        # 40 cycles (0.2 s at 200 Hz), however long a loaded machine takes for them.
        assert rig.run_until(lambda: len(rig.cycle_times) - first_cycle >= 40, WAIT_S)
        frames = rig.monitored()

        # Every SYNC carries limit(trajectory(t_cycle)), frame by frame, to DBC resolution.
        sent = setpoints_per_sync(frames)
        cycle_times = rig.cycle_times[first_cycle:]
        assert len(sent) == len(cycle_times) >= 40, (len(sent), len(cycle_times))
        limiter = SetpointLimiter(DESCRIPTION.limits.position, DESCRIPTION.limits.velocity)
        # The emulated joints start straight; the step bound covers the time since the
        # previous setpoint (the first: since enabling, at ``start``).
        previous, previous_s = np.zeros(N_JOINTS), start
        for (q_sent, dq_sent), t in zip(sent, cycle_times):
            q, dq = trajectory.sample(t)
            dt = step_dt(t - previous_s, rig.period_s)
            q, dq, slewed = limiter.apply(q, dq, previous, dt)
            # A slewed setpoint is the previous one (as sent: rounded) plus the step, so
            # it may be off by two DBC half-steps (a loaded machine's late cycles slew),
            # and the last step of a slew carries the velocity that covers the rest in
            # dt: off by that rounding over dt.
            np.testing.assert_allclose(q_sent, q, atol=1.1e-4 if slewed else 0.6e-4)
            np.testing.assert_allclose(dq_sent, dq, atol=0.6e-3 + (1.1e-4 / dt if slewed else 0))
            previous, previous_s = q_sent, t
        assert np.ptp(np.array([q for q, _ in sent]), axis=0).max() > 0.2   # it moved

        # A joint state is the FEEDBACK frames answering one SYNC (the newest all answered).
        feedback = {}
        for name, signals in decoded(frames, 'FEEDBACK_'):
            feedback[(int(name.split('_')[1]), signals['SYNC_ECHO'])] = signals
        state = rig.bridge.joint_state()
        modules = rig.bridge.modules[:N_JOINTS]

        def answers(echo):
            return all((m.node_id, echo) in feedback and
                       (state.positions[k], state.velocities[k], state.efforts[k]) ==
                       pytest.approx(tuple(feedback[(m.node_id, echo)][key] for key in
                                           ('POSITION', 'VELOCITY', 'TORQUE')), abs=1e-9)
                       for k, m in enumerate(modules))
        assert any(answers(echo) for echo in range(256)), state
        assert np.all(np.abs(state.efforts) <= DESCRIPTION.limits.torque)
        torques = [signals['TORQUE'] for _, signals in decoded(frames, 'FEEDBACK_')]
        if rig.time_scale == 1.0:
            assert np.max(np.abs(torques)) > 1e-3
        # else: with a stretched period the servos (time constant 22 ms) have settled at
        # every SYNC, where their torque rounds to 0 at the DBC's 1e-3 N*m.
        # The emulated joints follow the setpoints. The FEEDBACK answering SYNC k reports
        # the joint after one period towards setpoint k-1 (SYNC k applies setpoint k after
        # integrating). Median 0.004 rad here, 0.003 rad with the period 10x stretched;
        # paired one cycle off 0.006 and 0.05 rad, joints left straight ~0.28 rad. The
        # bound is relative to the motion (1.1 rad) for a machine loaded by others.
        measured, commanded = tracking_pairs(frames)
        assert len(measured) >= 20, len(measured)
        motion = np.ptp(commanded, axis=0).max()
        error = np.median(np.abs(measured - commanded))
        assert error < 0.02 * motion, (error, motion)
        assert np.corrcoef(measured.ravel(), commanded.ravel())[0, 1] > 0.98

    def test_one_joint_state_per_sync_whose_work_is_the_bodys(self, make_rig):
        # The energy monitor's rule (mean torque times displacement per interval, the
        # DBC's FEEDBACK semantics) over the bridge's joint states, one per SYNC,
        # against the emulated servos' own work between the same two SYNCs.
        rig = reporting(make_rig(STREAMING))
        sampled = []       # (s, J): each SYNC's instant (monotonic, the bridge's stamps'
        on_sync = rig.emulator._on_sync     # clock) and the servos' work when answering it

        def answering(counter, now, sync_s):
            on_sync(counter, now, sync_s)
            sampled.append((sync_s, rig.emulator.servos.interval_means.work_j))
        rig.emulator._on_sync = answering

        def body_work_at(stamps):
            """The servos' work (J) at the SYNC each stamp says went out then: looked up by
            time, as the 8-bit SYNC counter wraps within the window."""
            instants, works = (np.array(column) for column in zip(*sampled))
            nearest = np.abs(instants[None, :] - stamps[:, None]).argmin(axis=1)
            # (half a period: the stamp is read after the send returns, a thread switch later)
            assert np.abs(instants[nearest] - stamps).max() < 0.5 * rig.period_s
            return works[nearest]
        window_cycles = 400                # 2 s at 200 Hz, past the 0.5 s ramp
        times, q, dq = ramped_gait(duration_s=rig.scaled(3.5))
        start = time.monotonic()
        rig.bridge.set_trajectory(NAMES, times, q, dq, start, start)

        states = []

        def taken_for_cycles(first, cycles):
            def done():      # taken every cycle, as the node publishes them
                since = states[-1].stamp_s if states else -math.inf
                states.extend(rig.bridge.joint_states_since(since))
                return len(rig.cycle_times) - first >= cycles
            return done
        assert rig.run_until(taken_for_cycles(len(rig.cycle_times), 100), WAIT_S)   # the ramp
        del states[:-1]
        assert rig.run_until(taken_for_cycles(len(rig.cycle_times), window_cycles), 4 * WAIT_S)
        states = states[1:]
        stamps = np.array([s.stamp_s for s in states])
        assert len(stamps) >= 0.9 * window_cycles, len(stamps)
        # one joint state per SYNC, none skipped, stamped with when its SYNC went out:
        # after its cycle's start (the cycle's work before it), before the next cycle's
        cycles = np.array(rig.cycle_times)
        in_cycle = np.searchsorted(cycles, stamps, side='right') - 1
        np.testing.assert_array_equal(np.diff(in_cycle), 1)
        assert np.all(stamps > cycles[in_cycle]), (stamps - cycles[in_cycle]).min()
        _, rule_work = interval_work(stamps, np.array([s.positions for s in states]),
                                     np.array([s.efforts for s in states]),
                                     stamps[0], stamps[-1])
        body_work = np.diff(body_work_at(stamps))
        assert body_work.sum() > 0.05 * (stamps[-1] - stamps[0])       # the load takes power
        # The rule holds where an interval is short against the servo's response (time
        # constant 22 ms): a cycle stalled by a busy machine, or a period stretched for the
        # VM, holds a whole response, where the product of interval means is no longer the
        # mean of the product. Both sides are summed over the same regular intervals.
        regular = np.diff(stamps) <= 1.5 * rig.period_s
        print(f'work over {regular.sum()} of {regular.size} intervals: rule '
              f'{rule_work[regular].sum():.4f} J, servos {body_work[regular].sum():.4f} J; '
              f'all intervals {rule_work.sum():.4f} J vs {body_work.sum():.4f} J')
        if rig.time_scale == 1.0:
            assert regular.mean() >= 0.5, f'{regular.mean():.0%} of the intervals regular'
            assert rule_work[regular].sum() == pytest.approx(body_work[regular].sum(), rel=0.05)

    @through_the_kernel
    def test_all_modules_report_and_diagnostics_are_ok(self, make_rig):
        rig = reporting(make_rig(PATIENT))
        constant_trajectory(rig, np.zeros(N_JOINTS))

        def all_ok():
            # A loaded machine may run the loop slow: that warning is right, and tested
            # in test/core/test_bridge_loop_timing.py.
            items = rig.bridge.diagnostics(time.monotonic())
            return all(i.level is Level.OK or (i.name == 'bridge' and i.level is Level.WARN
                                               and 'control loop slow' in i.message)
                       for i in items), items
        assert rig.run_until(lambda: all_ok()[0], WAIT_S), all_ok()[1]
        assert len(all_ok()[1]) == 2 + len(DESCRIPTION.can.node_ids)
        assert not np.any(np.isnan(rig.bridge.joint_state().positions))

    # -- safety -------------------------------------------------------------------------
    def test_command_watchdog_holds_the_pose_then_disables(self, enabled):
        rig, bridge = enabled, enabled.bridge
        q = np.linspace(-0.2, 0.2, N_JOINTS)
        now = time.monotonic()
        bridge.set_trajectory(NAMES, [0.0, 0.05], [list(q), list(q)], [[], []], now, now)
        assert rig.run_until(lambda: bridge.state is BridgeState.HOLDING, WAIT_S)
        assert time.monotonic() - now >= bridge.settings.command_timeout_s
        hold = bridge.last_setpoints[0]         # on the way to q, or q if there already
        rig.monitored()
        rig.run_for(0.05)
        frames = rig.monitored()
        held = setpoints_per_sync(frames)
        assert held and all(np.allclose(qs, hold, atol=1e-4) and not np.any(dqs)
                            for qs, dqs in held)
        assert rig.run_until(lambda: bridge.state is BridgeState.DISABLED, WAIT_S)
        assert time.monotonic() - now >= bridge.settings.disable_timeout_s
        assert 'command timeout' in bridge.reason
        frames += rig.monitored()
        assert ('ENABLE', {'ENABLE_COMMAND': 0}) in decoded(frames, 'ENABLE')
        assert rig.run_until(lambda: all(s is proto.ModuleState.DISABLED
                                         for s in rig.emulator.states.values()), WAIT_S)
        # A new trajectory after a command timeout enables again (auto_enable).
        constant_trajectory(rig, hold)
        assert bridge.state is BridgeState.ENABLED

    def test_silent_module_is_stale_and_the_robot_stops(self, enabled):
        rig, bridge = enabled, enabled.bridge
        rig.emulator.set_faults(FaultInjection(silent=frozenset({3})))
        # The trajectory is renewed every cycle, as the gait node streams it: on a loaded
        # machine the 40 cycles to stale outlast FAST's command timeouts.
        assert rig.run_until(lambda: constant_trajectory(rig, np.zeros(N_JOINTS))
                             or bridge.state is BridgeState.FAULT, WAIT_S)
        limit_s = bridge.settings.feedback_timeout_cycles * bridge.settings.period_s
        assert 'module 3 (joint_3) stale' in bridge.reason, list(bridge.events)[-8:]
        # Stale at the first cycle at which its last FEEDBACK (read at a cycle) is older
        # than the limit, not one cycle later: on the cycles' own times, so a loaded
        # machine that runs fewer cycles makes no difference.
        heard = bridge.modules[2].feedback_s
        faulted, before = rig.cycle_times[-1], rig.cycle_times[-2]
        assert faulted - heard > limit_s >= before - heard, (faulted, before, heard)
        item = {i.name: i for i in bridge.diagnostics(time.monotonic())}['module 3 (joint_3)']
        assert item.level is Level.ERROR and 'stale' in item.message
        assert rig.run_until(lambda: rig.emulator.states[1] is proto.ModuleState.DISABLED, WAIT_S)
        ok, message = bridge.enable(True, time.monotonic())
        assert not ok and 'module 3 (joint_3) silent' in message
        rig.emulator.set_faults(FaultInjection())
        assert rig.run_until(lambda: not bridge.modules[2].stale, WAIT_S), rig_summary(rig)
        assert bridge.enable(True, time.monotonic())[0]
        assert bridge.state is BridgeState.ENABLED

    def test_emergency_stop_goes_out_at_once_and_latches(self, enabled):
        rig, bridge = enabled, enabled.bridge
        rig.monitored()
        bridge.emergency_stop(time.monotonic())
        # On the bus before the next control cycle.
        assert wait_for_frame(rig, 'ESTOP', {'ESTOP_SOURCE': proto.EstopSource.OPERATOR})
        assert rig.run_until(lambda: all(s is proto.ModuleState.ESTOP
                                         for s in rig.emulator.states.values()), WAIT_S)
        assert wait_for_frame(rig, 'HOST_HEARTBEAT', {'HOST_STATE': proto.HostState.ESTOP})
        stopped = [t for _, t in rig.emulator.events if t.endswith('e-stop')]
        assert sorted(stopped) == sorted(f'module {n} e-stop' for n in rig.emulator.node_ids)
        constant_trajectory(rig, np.zeros(N_JOINTS))       # no auto-enable out of an e-stop
        assert bridge.enable(False, time.monotonic())[0]
        frames = []
        assert rig.run_until(lambda: frames.extend(rig.monitored()) or
                             len(decoded(frames, 'ESTOP')) >= 2, WAIT_S)  # repeated while latched
        assert bridge.state is BridgeState.ESTOP
        assert not setpoints_per_sync(frames)
        ok, _ = bridge.enable(True, time.monotonic())
        assert ok and bridge.state is BridgeState.ENABLED
        assert rig.run_until(lambda: all(s is proto.ModuleState.ENABLED
                                         for s in rig.emulator.states.values()), WAIT_S)

    def test_estop_frame_from_another_node_latches_the_bridge(self, enabled):
        enabled.inject(enabled.bridge.protocol.estop_frame())
        assert enabled.run_until(lambda: enabled.bridge.state is BridgeState.ESTOP, WAIT_S)

    @through_the_kernel
    def test_modules_stop_on_their_own_when_the_host_dies(self, make_rig):
        # PATIENT_FIRMWARE_S, not the firmware's 0.1 s: on virtual the heartbeat is a Python
        # thread a loaded machine delays by more; the check is term by term, so any
        # timeout proves the same (the vcan VM's kernel BCM keeps its period).
        rig = reporting(make_rig(PATIENT, watchdog_timeout_s=PATIENT_FIRMWARE_S))
        constant_trajectory(rig, np.zeros(N_JOINTS))
        assert rig.run_until(lambda: all(s is proto.ModuleState.ENABLED
                                         for s in rig.emulator.states.values()), WAIT_S)
        # The host process dies: its socket closes (and with it the heartbeat), no safe stop.
        rig.bridge.notifier.stop()
        rig.bridge.bus.shutdown()
        died = time.monotonic()
        deadline = died + rig.scaled(2.0)
        ticks = [died]
        while time.monotonic() < deadline and any(
                s is not proto.ModuleState.WATCHDOG_STOP for s in rig.emulator.states.values()):
            ticks.append(time.monotonic())
            rig.emulator.tick(ticks[-1])
            time.sleep(proto.EMULATOR_TICK_PERIOD_S)     # the firmware timer's pacing
        assert all(s is proto.ModuleState.WATCHDOG_STOP for s in rig.emulator.states.values())
        # The bound proto.WATCHDOG_STOP_BOUND_S is heartbeat age + timeout + one tick:
        # checked term by term on the times of this run (the last heartbeat the modules
        # heard, the ticks run), so a loaded machine's late ticks make no difference.
        timeout_s = rig.emulator.watchdog_timeout_s
        heard = rig.emulator.last_heartbeat_s
        assert len(ticks) >= 2, 'the modules stopped before the host died'
        assert ticks[-1] - heard > timeout_s >= ticks[-2] - heard, (ticks[-2:], heard)
        lines = [t for _, t in rig.emulator.events if t.endswith('watchdog stop')]
        assert len(lines) == len(rig.emulator.node_ids)

    @through_the_kernel
    def test_heartbeat_period(self, rig):
        rig.monitored()
        rig.run_for(0.3)
        stamps = [f.timestamp for f in rig.monitored() if f.arbitration_id == proto.HEARTBEAT_ID]
        assert len(stamps) >= 10
        # The mean period: python-can's thread task catches up after a stall of this process.
        mean_period = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
        assert mean_period == pytest.approx(proto.HEARTBEAT_PERIOD_S, rel=0.25)

    @pytest.mark.parametrize('mutate, reason', [
        (lambda p, v, n: (p[:1] + [[np.nan] * N_JOINTS] + p[2:], v, n), 'not finite'),
        (lambda p, v, n: (p[:1] + [[np.inf] * N_JOINTS] + p[2:], v, n), 'not finite'),
        (lambda p, v, n: ([p[0], p[1][:-1]] + p[2:], v, n), '7 positions for 8 joints'),
        (lambda p, v, n: (p, [[0.0] * (N_JOINTS + 1)] * len(p), n), '9 velocities'),
        (lambda p, v, n: (p, v, n[:-1]), 'joint names'),
    ], ids=['nan', 'inf', 'short-point', 'long-velocities', 'missing-joint'])
    def test_bad_trajectories_are_rejected_and_nothing_is_sent(self, rig, mutate, reason):
        bridge = rig.bridge
        positions = [[0.1] * N_JOINTS for _ in range(3)]
        positions, velocities, names = mutate(positions, [[]] * 3, list(NAMES))
        rig.monitored()
        now = time.monotonic()
        with pytest.raises(TrajectoryRejected, match=reason):
            bridge.set_trajectory(names, [0.0, 0.1, 0.2], positions, velocities, now, now)
        rig.run_for(0.05)
        frames = rig.monitored()
        assert not decoded(frames, 'SETPOINT_') and not decoded(frames, 'ENABLE')
        assert bridge.state is BridgeState.DISABLED
        assert bridge.counts['trajectories_rejected'] == 1
        assert reason in bridge.last_rejection

    def test_bad_trajectory_leaves_the_running_one_in_charge(self, enabled):
        rig, bridge = enabled, enabled.bridge
        q = np.full(N_JOINTS, 0.05)
        constant_trajectory(rig, q)
        rig.run_for(0.03)
        now = time.monotonic()
        with pytest.raises(TrajectoryRejected):
            bridge.set_trajectory(NAMES, [0.0], [[np.nan] * N_JOINTS], [[]], now, now)
        rig.monitored()
        rig.run_for(0.1)
        assert all(np.allclose(qs, q, atol=1e-4) for qs, _ in setpoints_per_sync(rig.monitored()))

    @pytest.mark.parametrize('frame, counter', [
        (can.Message(arbitration_id=proto.feedback_id(2), data=bytes(5), is_extended_id=False),
         'rx_wrong_length'),
        (can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False), 'rx_unknown_id'),
        (can.Message(arbitration_id=proto.feedback_id(2), data=b'\xff' * 8,
                     is_extended_id=False), 'rx_out_of_range'),
        (can.Message(arbitration_id=proto.feedback_id(2), data=bytes(8), is_extended_id=True),
         'rx_bad_format'),
    ], ids=['wrong-length', 'unknown-id', 'out-of-range', 'extended-id'])
    def test_malformed_frames_are_counted_and_ignored(self, rig, frame, counter):
        bridge = rig.bridge
        bridge.diagnostics(time.monotonic())
        before = bridge.counts[counter]
        rig.inject(frame)
        assert rig.run_until(lambda: bridge.counts[counter] == before + 1, WAIT_S)
        assert bridge.state is BridgeState.DISABLED and not bridge.modules[1].stale
        bus = {i.name: i for i in bridge.diagnostics(time.monotonic())}['can bus']
        assert bus.level is Level.WARN and 'malformed' in bus.message
        assert dict(bus.values)[counter] == str(before + 1)

    def test_corrupted_and_delayed_modules(self, make_rig):
        faults = FaultInjection(corrupt=frozenset({2}), delayed=frozenset({4}),
                                reply_delay_s=0.1)
        rig = make_rig(faults=faults)
        bridge = rig.bridge
        sent = rig.emulator.counts
        kinds = ('truncated', 'out_of_range', 'unused_id')
        # Until enough of each corruption went out and the delayed replies lag 3 cycles
        # (0.1 s is 20 cycles at 200 Hz; a loaded machine runs fewer in that time).
        assert rig.run_until(lambda: all(sent[f'corrupted_{k}'] > 3 for k in kinds)
                             and bridge.modules[3].lag_cycles >= 3, WAIT_S)
        # Each corrupted frame the emulator sent is counted, but the last cycle's or two
        # still on their way.
        sent = rig.emulator.counts
        for counter, kind in (('rx_wrong_length', 'truncated'), ('rx_out_of_range', 'out_of_range'),
                              ('rx_unknown_id', 'unused_id')):
            assert sent[f'corrupted_{kind}'] > 3, kind
            assert sent[f'corrupted_{kind}'] - 2 <= bridge.counts[counter] \
                <= sent[f'corrupted_{kind}'], (counter, bridge.counts[counter], sent)
        items = {i.name: i for i in bridge.diagnostics(time.monotonic())}
        assert items['module 2 (joint_2)'].level in (Level.STALE, Level.ERROR)
        delayed = items['module 4 (joint_4)']
        assert delayed.level is Level.WARN and 'late' in delayed.message
        assert bridge.modules[3].lag_cycles >= 3

    def test_module_fault_code_stops_the_robot_and_blocks_enable(self, enabled):
        rig, bridge = enabled, enabled.bridge
        rig.emulator.set_faults(FaultInjection(faulted=frozenset({5}),
                                               fault_code=proto.FaultCode.OVERTEMPERATURE))
        assert rig.run_until(lambda: bridge.state is BridgeState.FAULT, WAIT_S)
        assert 'module 5 (joint_5) fault' in bridge.reason
        assert rig.run_until(lambda: bridge.modules[4].fault_code
                             is proto.FaultCode.OVERTEMPERATURE, WAIT_S)
        item = {i.name: i for i in bridge.diagnostics(time.monotonic())}['module 5 (joint_5)']
        assert item.level is Level.ERROR and 'OVERTEMPERATURE' in item.message
        assert dict(item.values)['temperature_c'] == '95.0'
        ok, message = bridge.enable(True, time.monotonic())
        assert not ok and 'OVERTEMPERATURE' in message

    def test_a_fault_report_superseded_within_one_cycle_still_stops_the_robot(self, enabled):
        rig, bridge = enabled, enabled.bridge
        protocol = bridge.protocol
        # Both read in the same cycle: the OK one is newer, the fault must not be lost.
        rig.inject(protocol.status_frame(4, 24.0, 30.0, proto.FaultCode.OVERCURRENT,
                                         proto.ModuleState.FAULT))
        rig.inject(protocol.status_frame(4, 24.0, 30.0, proto.FaultCode.NONE,
                                         proto.ModuleState.ENABLED))
        assert rig.run_until(lambda: bridge.state is BridgeState.FAULT, WAIT_S)
        assert 'module 4 (joint_4) fault OVERCURRENT' in bridge.reason

    @through_the_kernel
    def test_bus_off_is_reported_and_recovered(self, enabled):
        rig, bridge = enabled, enabled.bridge
        rig.inject(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
        assert rig.run_until(lambda: bridge.state is BridgeState.FAULT, WAIT_S)
        assert bridge.reason == 'CAN bus-off'
        assert (Level.ERROR, 'CAN bus-off: the controller stopped transmitting') in bridge.events
        rig.inject(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True,
                               data=bytes(8)))
        # Recovered by the restart frame or by the next valid frame, whichever comes first.
        assert rig.run_until(lambda: bridge.health.state == 'ok', WAIT_S)
        assert bridge.health.recoveries == 1 and bridge.health.bus_off_count == 1
        bus = {i.name: i for i in bridge.diagnostics(time.monotonic())}['can bus']
        assert 'recovered from bus-off 1x' in bus.message
        assert bridge.state is BridgeState.FAULT        # latched until the operator enables
        assert bridge.enable(True, time.monotonic())[0]

    def test_full_transmit_queue_neither_crashes_nor_blocks(self, enabled, monkeypatch):
        rig, bridge = enabled, enabled.bridge
        # Fewer cycles than the feedback timeout (no SYNC, no feedback): the bridge stays
        # ENABLED throughout, with a fresh trajectory every cycle, however slow the CPU.
        cycles = FAST.feedback_timeout_cycles * 3 // 4
        working = cycle_durations(rig, cycles)       # the same cycles with a working bus

        def enobufs(msg, timeout=None):
            raise can.CanOperationError('Failed to transmit: No buffer space available',
                                        errno.ENOBUFS)
        real_send = bridge.bus.send
        monkeypatch.setattr(bridge.bus, 'send', enobufs)
        syncs = bridge.counts['tx_frames']
        without_sync = bridge.counts['cycles_without_sync']
        failing = cycle_durations(rig, cycles)
        assert bridge.state is BridgeState.ENABLED
        # Blocking would be forever (or a send timeout per frame); not blocking, a cycle
        # costs about what one with a working bus costs, both measured in this run.
        assert np.median(failing) <= 3 * np.median(working), (np.median(failing),
                                                              np.median(working))
        assert bridge.health.tx_queue_full >= cycles and bridge.counts['tx_frames'] == syncs
        assert bridge.counts['cycles_without_sync'] - without_sync == cycles
        bus = {i.name: i for i in bridge.diagnostics(time.monotonic())}['can bus']
        assert bus.level is Level.WARN and 'transmit queue full' in bus.message
        monkeypatch.setattr(bridge.bus, 'send', real_send)
        rig.monitored()
        rig.run_for(0.05)
        assert setpoints_per_sync(rig.monitored())

    def test_command_frames_lost_to_a_full_queue_go_out_later_in_order(self, enabled,
                                                                      monkeypatch):
        rig, bridge = enabled, enabled.bridge
        real_send = bridge.bus.send

        def full(msg, timeout=None):
            raise can.CanOperationError('Transmit buffer full')
        monkeypatch.setattr(bridge.bus, 'send', full)
        assert bridge.enable(False, time.monotonic())[0]
        monkeypatch.setattr(bridge.bus, 'send', real_send)
        assert rig.run_until(lambda: all(s is proto.ModuleState.DISABLED
                                         for s in rig.emulator.states.values()), WAIT_S)
        # An ENABLE still waiting when an e-stop comes must not go out after it.
        monkeypatch.setattr(bridge.bus, 'send', full)
        assert bridge.enable(True, time.monotonic())[0]
        bridge.emergency_stop(time.monotonic())
        rig.emulator.events.clear()
        monkeypatch.setattr(bridge.bus, 'send', real_send)
        assert rig.run_until(lambda: all(s is proto.ModuleState.ESTOP
                                         for s in rig.emulator.states.values()), WAIT_S)
        rig.run_for(0.05)
        assert set(rig.emulator.states.values()) == {proto.ModuleState.ESTOP}
        assert not [t for _, t in rig.emulator.events if t.endswith(' enabled')]

    def test_closing_the_bridge_disables_the_modules(self, enabled):
        enabled.monitored()
        enabled.bridge.close()
        assert wait_for_frame(enabled, 'ENABLE', {'ENABLE_COMMAND': 0})


class TestBridgeBackToBackVirtual(BridgeBackToBack):
    """The suite on python-can's in-process virtual bus."""

    def test_real_full_virtual_queue(self, make_rig):
        """A receiver whose queue is full makes python-can's send fail: counted, not fatal."""
        rig = make_rig()
        rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), 2.0)
        working = cycle_durations(rig, 20)
        stuck = can.Bus(interface='virtual', channel=rig.config.channel, rx_queue_size=4)
        try:
            failing = cycle_durations(rig, 20)
            # Not blocked: about as long as the cycles before the receiver got stuck.
            assert np.median(failing) <= 3 * np.median(working), (np.median(failing),
                                                                  np.median(working))
            assert rig.bridge.health.tx_queue_full > 0
        finally:
            stuck.shutdown()
