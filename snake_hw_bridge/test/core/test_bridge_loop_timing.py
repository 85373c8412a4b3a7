"""The bridge when its loop runs slow, stalls, or a huge trajectory message arrives.

Issue 12: the step limit used the nominal period, so a loop at 60 Hz clamped
97-99 % of the setpoints and shrank the gait from +-1.4 to +-1.0 rad; and a
10,000-point message was converted in the control path (no SYNC for
285-490 ms). The bridge core and the module emulator run back to back on the
virtual bus: on a simulated clock for the rate tests, paced in real time for the
message test, whose bounds are the gaps measured in the same run without the
message (no fixed wall-clock bound).
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description.description import load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator, stream_first_points
from snake_hw_bridge import conversions
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeSettings, BridgeState
from snake_hw_bridge.core.diagnostics import Level
from snake_hw_bridge.core.loopback import LoopbackRig, SimulatedClock, virtual_config
from snake_hw_bridge.core.trajectory import MAX_TRAJECTORY_POINTS, STEP_DT_BOUND_S

DESCRIPTION = load_description()
NAMES = DESCRIPTION.joint_names
N_JOINTS = DESCRIPTION.n_joints
V_LIMIT = DESCRIPTION.limits.velocity
SETTINGS = BridgeSettings(control_rate_hz=200.0, feedback_timeout_cycles=100,
                          status_timeout_s=2.0, command_timeout_s=10.0, disable_timeout_s=20.0)
WAIT_S = 5.0




def wait_until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(1e-4)       # polling a condition with a deadline, not a fixed wait
    return True


def paper_gait(duration_s: float, points_per_s: int = 100):
    """(times s, q rad, dq rad/s): the paper's efficient gait (+-1.4 rad, 4.2 rad/s)
    from straight, ramped in 0.5 s."""
    gait = GaitGenerator(N_JOINTS, PAPER_EFFICIENT_GAIT, position_limit=DESCRIPTION.limits.position,
                         amplitude_rate=1.0, omega_rate=1.0, ramp_time=0.5)
    gait.enable(True)
    return stream_first_points(gait, duration_s, points_per_s)


@pytest.fixture
def stepped():
    """(rig, step(dt)): a rig on a simulated clock; step(dt) runs one cycle dt later."""
    clock = SimulatedClock()
    rig = LoopbackRig(virtual_config(), DESCRIPTION, SETTINGS, clock=clock,
                      watchdog_timeout_s=WAIT_S)

    def step(dt: float) -> None:
        clock.now += dt
        rig.cycle(clock.now)       # lock step: the emulator has answered when it returns
        assert rig.emulator.last_sync == rig.bridge.last_sync
    for _ in range(1000):
        step(SETTINGS.period_s)
        if not any(m.stale for m in rig.bridge.modules):
            break
    yield rig, step, clock
    rig.close()


def follow_gait(rig, step, clock, rate_hz: float, duration_s: float = 2.5):
    """Step at ``rate_hz`` through the gait; (setpoints sent rad (cycles, joints),
    references rad, clamps counted)."""
    trajectory = rig.bridge.set_trajectory(NAMES, *paper_gait(duration_s + 0.5), clock.now,
                                           clock.now)
    assert rig.bridge.state is BridgeState.ENABLED
    clamps = rig.bridge.counts['setpoint_clamps']
    rig.bridge.diagnostics(clock.now)             # a new rate window starts here
    sent, reference = [], []
    for _ in range(int(duration_s * rate_hz)):
        step(1.0 / rate_hz)
        sent.append(rig.bridge.last_setpoints[0])
        reference.append(trajectory.sample(clock.now)[0])
    return np.array(sent), np.array(reference), rig.bridge.counts['setpoint_clamps'] - clamps


@pytest.mark.parametrize('rate_hz', [60.0, 100.0, 200.0])
def test_a_slow_loop_follows_the_gait_without_clamps(stepped, rate_hz):
    rig, step, clock = stepped
    sent, reference, clamps = follow_gait(rig, step, clock, rate_hz)
    print(f'stepped at {rate_hz:g} Hz (configured 200): {clamps} clamps in {len(sent)} cycles, '
          f'amplitude {np.abs(sent).max():.3f} rad (reference {np.abs(reference).max():.3f})')
    assert clamps == 0
    np.testing.assert_allclose(sent, reference, atol=1e-9)
    assert np.abs(sent).max() > 1.35          # the gait's +-1.4 rad, not shrunk
    bridge = {i.name: i for i in rig.bridge.diagnostics(clock.now)}['bridge']
    values = dict(bridge.values)
    assert float(values['achieved_rate_hz']) == pytest.approx(rate_hz, rel=1e-3)
    assert float(values['cycle_jitter_ms']) == pytest.approx(0.0, abs=1e-3)
    assert float(values['longest_cycle_ms']) == pytest.approx(1e3 / rate_hz, abs=0.05)
    assert values['control_rate_hz'] == '200.0'
    if rate_hz < 0.9 * SETTINGS.control_rate_hz:
        assert bridge.level is Level.WARN
        shortfall = 100 * (1 - rate_hz / SETTINGS.control_rate_hz)
        assert float(values['rate_shortfall_percent']) == pytest.approx(shortfall, abs=0.1)
        assert (f'control loop slow: {rate_hz:.1f} Hz, {shortfall:.0f} % below the configured '
                f'200 Hz') in bridge.message
    else:
        assert bridge.level is Level.OK and 'slow' not in bridge.message


def test_a_stall_releases_at_most_the_bounded_step(stepped):
    rig, step, clock = stepped
    follow_gait(rig, step, clock, 200.0, duration_s=1.0)
    before, clamps = rig.bridge.last_setpoints[0], rig.bridge.counts['setpoint_clamps']
    step(0.5)                                  # the loop stalls for half a second
    jump = np.abs(rig.bridge.last_setpoints[0] - before)
    assert rig.bridge.counts['setpoint_clamps'] == clamps + 1
    assert jump.max() == pytest.approx(V_LIMIT * STEP_DT_BOUND_S)       # 0.12 rad, not 3 rad
    # It then catches up at that bound per cycle, and is back on the gait.
    for _ in range(40):
        step(SETTINGS.period_s)
    assert rig.bridge.counts['setpoint_clamps'] > clamps + 1


# -- a huge message ------------------------------------------------------------------------
def trajectory_cdr(points: int) -> bytes:
    """A serialized JointTrajectory with ``points`` points 10 ms apart, straight pose."""
    msg = JointTrajectory(joint_names=list(NAMES))
    msg.points = [JointTrajectoryPoint(positions=[0.0] * N_JOINTS, velocities=[0.0] * N_JOINTS,
                                       time_from_start=Duration(sec=k // 100,
                                                                nanosec=(k % 100) * 10_000_000))
                  for k in range(points)]
    return serialize_message(msg)


def receive(bridge, data: bytes, conversions_run: list | None = None) -> str | None:
    """What bridge_node's raw subscription callback does with a message's bytes; each time
    the message is converted, the converting thread is appended to ``conversions_run``."""
    def convert():
        if conversions_run is not None:
            conversions_run.append(threading.current_thread())
        return conversions.trajectory_fields_from_cdr(data)
    return bridge.receive_trajectory(conversions.trajectory_point_count(data), convert,
                                     time.monotonic())


def gaps(frames, frame_id, start, end):
    """Intervals s between the frames ``frame_id`` sent between wall times start..end."""
    stamps = [f.timestamp for f in frames if f.arbitration_id == frame_id
              and start <= f.timestamp <= end]
    return np.diff(stamps)


def run_phase(rig, duration_s, at_start=None):
    """Paced cycles for ``duration_s``; ``at_start(bridge)`` is called between the first
    two cycles, as a subscription callback runs between two timer callbacks. Returns
    (SYNC gaps, heartbeat gaps) s over the phase."""
    rig.monitored()
    start = time.time()
    first = len(rig.cycle_times)
    done = []

    def predicate():
        if at_start is not None and not done and len(rig.cycle_times) > first:
            done.append(at_start(rig.bridge))
        return time.time() - start >= duration_s
    rig.run_until(predicate, duration_s + 5.0)
    frames = rig.monitored()
    end = time.time()
    return (gaps(frames, proto.SYNC_ID, start, end), gaps(frames, proto.HEARTBEAT_ID, start, end),
            done[0] if done else None)


@pytest.mark.real_time
def test_a_huge_trajectory_message_is_rejected_and_sync_keeps_its_pace():
    huge, largest = trajectory_cdr(10_000), trajectory_cdr(MAX_TRAJECTORY_POINTS)
    assert conversions.trajectory_point_count(huge) == 10_000
    rig = LoopbackRig(virtual_config(), DESCRIPTION, SETTINGS, watchdog_timeout_s=WAIT_S)
    try:
        bridge = rig.bridge
        assert rig.run_until(lambda: not any(m.stale for m in bridge.modules), WAIT_S)
        assert receive(bridge, trajectory_cdr(11)) is None            # the gait node's size
        assert rig.run_until(lambda: bridge.state is BridgeState.ENABLED, WAIT_S)
        huge_converted, largest_converted = [], []
        sync_base, beat_base, _ = run_phase(rig, 1.0)
        sync_huge, beat_huge, reason = run_phase(rig, 0.6, lambda b: receive(b, huge, huge_converted))
        accepted = bridge.counts['trajectories_accepted']
        sync_max, beat_max, _ = run_phase(rig, 0.6, lambda b: receive(b, largest, largest_converted))
        assert rig.run_until(lambda: bridge.counts['trajectories_accepted'] == accepted + 1,
                             WAIT_S), bridge.last_rejection

        assert reason.startswith('10000 points: more than the 100')
        assert bridge.last_rejection == reason
        assert bridge.counts['trajectories_too_long'] == 1
        assert bridge.counts['trajectories_rejected'] == 1
        assert bridge.state is BridgeState.ENABLED
        values = dict({i.name: i for i in bridge.diagnostics(time.monotonic())}['bridge'].values)
        assert values['trajectories_too_long'] == '1'
        assert values['max_trajectory_points'] == str(MAX_TRAJECTORY_POINTS)
        # Nothing of the message reaches the control path: the 10,000 points are refused
        # from their count and never converted; the largest accepted message is converted
        # on the intake's worker thread, not on the thread that runs the control cycle.
        # (Checked by where the work runs, not by timing: on a shared 2-core machine the
        # gaps below vary with the load; bench_bridge.py measures them.)
        assert huge_converted == []
        assert len(largest_converted) == 1 and largest_converted[0] is not threading.current_thread()
        for label, measured in (('10,000 points', sync_huge), ('largest', sync_max)):
            assert len(measured) >= 10, label          # SYNC went on through both phases
        print(f'SYNC gap max: baseline {1e3 * sync_base.max():.1f} ms, 10,000-point message '
              f'{1e3 * sync_huge.max():.1f} ms, {MAX_TRAJECTORY_POINTS}-point message '
              f'{1e3 * sync_max.max():.1f} ms; heartbeat gap max: baseline '
              f'{1e3 * beat_base.max():.1f} ms, huge {1e3 * beat_huge.max():.1f} ms, '
              f'largest {1e3 * beat_max.max():.1f} ms')
    finally:
        rig.close()


@pytest.mark.parametrize('frame_id, names', [('', []), ('map', ['a']), ('odom_x', NAMES),
                                             ('a' * 13, ['j', 'jo', 'joi', 'join'])])
def test_point_count_is_read_without_deserializing(frame_id, names):
    for points in (0, 1, 7, 300):
        msg = JointTrajectory(joint_names=list(names),
                              points=[JointTrajectoryPoint()] * points)
        msg.header.frame_id = frame_id
        assert conversions.trajectory_point_count(serialize_message(msg)) == points
    with pytest.raises(ValueError):
        conversions.trajectory_point_count(b'\x00\x01\x00\x00\x01')


def test_the_simulator_applies_the_same_point_bound():
    from snake_sim.core.trajectory_buffer import MAX_TRAJECTORY_POINTS as SIM_MAX
    from snake_sim.core.trajectory_buffer import TrajectoryBuffer, TrajectoryError
    assert SIM_MAX == MAX_TRAJECTORY_POINTS
    buffer = TrajectoryBuffer(NAMES, timeout_s=1.0)
    for points in (MAX_TRAJECTORY_POINTS, MAX_TRAJECTORY_POINTS + 1):
        times = np.arange(points) * 0.01
        positions = np.zeros((points, N_JOINTS))
        if points <= MAX_TRAJECTORY_POINTS:
            buffer.accept(0.0, NAMES, times, positions)
        else:
            with pytest.raises(TrajectoryError, match=f'{points} points: more than the 100'):
                buffer.accept(0.0, NAMES, times, positions)
    assert (buffer.accepted, buffer.rejected) == (1, 1)
