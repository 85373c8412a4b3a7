"""Trajectory validation, sampling and the setpoint limiter."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_hw_bridge.core.trajectory import SetpointLimiter, TrajectoryRejected, make_trajectory

NAMES = ['joint_1', 'joint_2', 'joint_3']


def traj(names=NAMES, times=(0.0, 1.0), positions=((0, 0, 0), (1, 2, 3)), velocities=None,
         start=10.0):
    velocities = velocities if velocities is not None else [[] for _ in positions]
    return make_trajectory(names, list(times), [list(p) for p in positions],
                           [list(v) for v in velocities], start, NAMES)


def test_without_velocities_sampling_is_linear_and_holds_after_the_end():
    t = traj(times=(0.0, 0.5, 1.0), positions=((0, 0, 0), (1, -1, 2), (1, 1, 1)))
    for u in np.linspace(0.0, 1.0, 23):
        q, dq = t.sample(10.0 + u)
        for j in range(3):
            assert q[j] == pytest.approx(np.interp(u, t.times_s, t.positions[:, j]))
    q, dq = t.sample(10.25)
    # the velocity between the points' slopes (np.gradient: [2, -2, 4] at the first
    # point, [1, 1, 1] at the second), as the simulator samples it (one rule)
    np.testing.assert_allclose(dq, [1.5, -0.5, 2.5])
    q, dq = t.sample(50.0)
    np.testing.assert_allclose(q, [1, 1, 1])
    np.testing.assert_array_equal(dq, 0.0)
    q, _ = t.sample(0.0)                             # before the start: the first point
    np.testing.assert_allclose(q, [0, 0, 0])


def test_given_velocities_make_a_cubic_hermite_segment():
    t = traj(velocities=((1, 1, 1), (3, 3, 3)))
    # q(1/2) = (q0 + q1)/2 + (v0 - v1)/8, dq(1/2) = 3/2 (q1 - q0) - (v0 + v1)/4 (h = 1 s)
    q, dq = t.sample(10.5)
    np.testing.assert_allclose(q, np.array([1, 2, 3]) / 2 - 0.25)
    np.testing.assert_allclose(dq, 1.5 * np.array([1, 2, 3]) - 1.0)
    # continuous in position and velocity at the points
    np.testing.assert_allclose(t.sample(10.0 + 1e-9)[1], [1, 1, 1], atol=1e-6)
    np.testing.assert_allclose(t.sample(11.0 - 1e-9)[1], [3, 3, 3], atol=1e-6)


def test_joint_order_follows_the_description():
    t = traj(names=['joint_3', 'joint_1', 'joint_2'], positions=((3, 1, 2), (3, 1, 2)))
    np.testing.assert_allclose(t.positions[0], [1, 2, 3])


@pytest.mark.parametrize('kwargs, reason', [
    (dict(positions=((0, 0, np.nan), (0, 0, 0))), 'point 0: positions not finite'),
    (dict(positions=((0, 0, 0), (0, np.inf, 0))), 'point 1: positions not finite'),
    (dict(velocities=((0, 0, 0), (0, 0, -np.inf))), 'point 1: velocities not finite'),
    (dict(times=(0.0, np.nan)), 'time_from_start not finite'),
    (dict(positions=((0, 0), (0, 0))), 'point 0: 2 positions for 3 joints'),
    (dict(velocities=((0, 0, 0), ())), 'velocities given for some points only'),
    (dict(velocities=((0, 0), (0, 0))), '2 velocities for 3 joints'),
    (dict(times=(0.5, 0.5)), 'strictly increasing'),
    (dict(times=(-0.1, 0.5)), 'strictly increasing'),
    (dict(names=['joint_1', 'joint_2', 'joint_9']), "missing ['joint_3'], unknown ['joint_9']"),
    (dict(names=['joint_1', 'joint_1', 'joint_2']), 'duplicate'),
    (dict(times=(), positions=()), 'no points'),
    (dict(start=np.nan), 'start time'),
])
def test_bad_trajectories_are_rejected_with_the_reason(kwargs, reason):
    with pytest.raises(TrajectoryRejected, match=reason.replace('[', r'\[').replace(']', r'\]')):
        traj(**kwargs)


LIMITER = SetpointLimiter(position_limit=1.5, velocity_limit=6.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=3, max_size=3),
       st.lists(st.floats(-50, 50), min_size=3, max_size=3),
       st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3), st.floats(1e-3, 0.05))
def test_limited_setpoints_stay_inside_the_limits(q, dq, previous, dt):
    q_out, dq_out, clamped = LIMITER.apply(np.array(q), np.array(dq), np.array(previous), dt)
    assert np.all(np.abs(q_out) <= 1.5 + 1e-12)
    assert np.all(np.abs(dq_out) <= 6.0)
    assert np.all(np.abs(q_out - previous) <= 6.0 * dt + 1e-12)
    assert clamped == (not (np.array_equal(q_out, q) and np.array_equal(dq_out, dq)))


def test_inside_the_limits_nothing_changes():
    q, dq = np.array([0.1, -0.2, 0.3]), np.array([1.0, -1.0, 0.0])
    q_out, dq_out, clamped = LIMITER.apply(q, dq, q - 0.01, 0.005)
    assert not clamped
    np.testing.assert_array_equal(q_out, q)
    np.testing.assert_array_equal(dq_out, dq)


def test_a_slew_ends_at_its_target_without_carrying_the_reference_past_it():
    # A drive moves its reference on with the velocity setpoint until the next setpoint
    # (interpolated position mode): at the end of a slew that velocity must not carry it
    # past the target (the full 6 rad/s did, by 0.15 rad, at a 10 Hz control rate).
    target, dt = np.array([1.0, -1.3, 0.2]), 0.1
    q = np.zeros(3)
    for step in range(4):
        q_next, dq, clamped = LIMITER.apply(target, np.zeros(3), q, dt)
        carried = q_next + dq * dt            # where the reference is one period later
        low, high = np.minimum(q, target), np.maximum(q, target)
        assert np.all((carried >= low - 1e-12) & (carried <= high + 1e-12)), (step, carried)
        far = np.abs(target - q) > 2 * LIMITER.velocity_limit * dt
        np.testing.assert_allclose(np.abs(dq[far]), LIMITER.velocity_limit)  # slewing on
        q = q_next
    np.testing.assert_allclose(q, target)
