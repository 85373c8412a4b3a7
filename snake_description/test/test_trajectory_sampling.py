"""The one JointTrajectory reading (snake_description.trajectory_sampling): how a
sequence of messages is followed and sampled, shared by the simulator, the bridge,
the energy monitor's tracking error and the bag report."""
import numpy as np
import pytest

from snake_description import trajectory_sampling

OMEGA = 3.0          # rad/s
STEP = 0.02          # s between points, as the gait node sends them


def gait_message(start, points=26):
    """One joint's sine from ``start`` s: times (P,), positions (P, 1), velocities (P, 1)."""
    t = start + STEP * np.arange(points)
    return t, np.sin(OMEGA * t)[:, None], (OMEGA * np.cos(OMEGA * t))[:, None]


def test_each_message_replaces_the_points_before_it_from_its_first_point_on():
    first = (np.array([0.0, 1.0, 2.0, 3.0]), np.array([[0.0], [1.0], [2.0], [3.0]]), None)
    second = (np.array([1.5, 2.5]), np.array([[10.0], [20.0]]), None)
    times, positions, velocities = trajectory_sampling.followed_points([first, second])
    np.testing.assert_array_equal(times, [0.0, 1.0, 1.5, 2.5])
    np.testing.assert_array_equal(positions[:, 0], [0.0, 1.0, 10.0, 20.0])
    assert np.isnan(velocities).all()
    # A point not after the earlier ones (its clock went back) is dropped.
    back = (np.array([1.0, 0.8, 2.0]), np.array([[1.0], [0.8], [2.0]]), None)
    times, _, _ = trajectory_sampling.followed_points([back])
    np.testing.assert_array_equal(times, [1.0, 2.0])
    assert trajectory_sampling.followed_points([])[0].size == 0


def test_points_with_velocities_are_followed_along_the_motion_not_its_chords():
    """The gait's 20 ms points of a sine: Hermite between them is within 1e-6 rad of the
    sine, the chords (points without velocities) off by ~(omega h)^2/8 = 4.5e-4 rad."""
    messages = [gait_message(0.5 * k) for k in range(4)]
    t = np.linspace(0.0, 1.9, 777)
    hermite = trajectory_sampling.sample_followed(*trajectory_sampling.followed_points(messages), t)
    chords = trajectory_sampling.sample_followed(
        *trajectory_sampling.followed_points([(m[0], m[1], None) for m in messages]), t)
    exact = np.sin(OMEGA * t)[:, None]
    assert np.abs(hermite - exact).max() < 1e-6
    assert np.abs(chords - exact).max() == pytest.approx((OMEGA * STEP) ** 2 / 8, rel=0.05)
    outside = trajectory_sampling.sample_followed(
        *trajectory_sampling.followed_points(messages), np.array([-0.1, 2.1]))
    assert np.isnan(outside).all()
