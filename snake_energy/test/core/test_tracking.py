"""snake_energy.core.tracking: the live tracking error against the gait's trajectories."""
import math

import numpy as np
import pytest

from snake_energy.core.tracking import TrackingWindow, tracking_percent

N = 8
ALPHA, BETA, OMEGA = 0.7, 0.8, 3.0


def serpenoid(t):
    """rad (T, N): Eq. 1, joints from 1 at the tail."""
    t = np.asarray(t, dtype=float)[:, None]
    return 2 * ALPHA * np.sin(OMEGA * t + np.arange(N) * BETA)


def feed(window, duration_s, lag_s=0.0, message_period_s=0.02, horizon_s=0.5):
    """Trajectories as the gait sends them (points 20 ms apart), joint states at 100 Hz
    that follow the reference ``lag_s`` late."""
    points = np.arange(0.0, horizon_s + 1e-9, 0.02)
    for start in np.arange(0.0, duration_s, message_period_s):
        window.push_reference(start, points, serpenoid(start + points))
    for t in np.arange(0.0, duration_s, 0.01):
        window.push_joint_state(t, serpenoid([t - lag_s])[0])


def test_a_lagging_body_has_the_rms_error_of_the_lag():
    window = TrackingWindow(10.0)
    lag = 0.02
    feed(window, 12.0, lag_s=lag)
    rms, amplitude = window.error(4.0, 10.0)
    # q - q_ref = 2 alpha (sin(x - omega lag) - sin x): RMS 2 alpha sqrt(2) |sin(omega lag / 2)|
    expected = 2 * ALPHA * math.sqrt(2) * abs(math.sin(OMEGA * lag / 2))
    assert rms == pytest.approx(expected, rel=0.02)
    assert amplitude == pytest.approx(2 * ALPHA, rel=1e-3)
    assert tracking_percent(rms, amplitude) == pytest.approx(100 * expected / (2 * ALPHA),
                                                             rel=0.02)


def test_perfect_tracking_is_the_interpolation_error_only():
    window = TrackingWindow(10.0)
    feed(window, 8.0)
    rms, _ = window.error(2.0, 7.0)
    assert rms < 1e-3      # the chord of 20 ms points: 2 alpha omega^2 h^2 / 8 at most


def test_a_newer_message_supersedes_the_older_from_its_start():
    window = TrackingWindow(10.0)
    window.push_reference(0.0, [0.0, 1.0, 2.0], np.zeros((3, 2)))
    window.push_reference(0.5, [0.0, 1.0], np.ones((2, 2)))
    q = window.reference_at([0.25, 0.5, 1.0, 1.5, 2.0])
    # knots (0, 0) of the first (its later points are superseded), then the second's
    np.testing.assert_allclose(q[:-1, 0], [0.5, 1.0, 1.0, 1.0])
    assert math.isnan(q[-1, 0])                 # past the last point: no reference


def test_no_reference_or_no_samples_give_nan():
    window = TrackingWindow(5.0)
    assert all(math.isnan(v) for v in window.error(0.0, 1.0))
    for t in np.arange(0.0, 2.0, 0.01):
        window.push_joint_state(t, np.zeros(N))
    assert all(math.isnan(v) for v in window.error(0.0, 1.0))
    window.push_reference(0.5, [0.0, 0.5], np.zeros((2, N)))   # covers part of the window
    assert math.isnan(window.error(0.0, 1.0)[0])
    assert math.isnan(tracking_percent(0.1, math.nan))


def test_a_restart_drops_the_history():
    window = TrackingWindow(5.0)
    feed(window, 3.0)
    window.push_joint_state(0.5, np.zeros(N))        # time went back
    assert all(math.isnan(v) for v in window.error(0.0, 1.0))
    with pytest.raises(ValueError, match='window_s'):
        TrackingWindow(0.0)


def test_the_monitor_and_the_bag_report_follow_one_reference_alike():
    """The same trajectories (with velocities) read by the live monitor's window and by the
    report's TrajectoryReference (stamps in ns) give the same reference, the Hermite one
    between points (within 1e-5 rad of the serpenoid itself; the chords are 6e-4 off)."""
    from snake_description import trajectory_sampling
    from snake_energy.bags.series import TrajectoryReference
    points = np.arange(0.0, 0.5 + 1e-9, 0.02)
    window, messages = TrackingWindow(10.0), []
    for start in np.arange(0.0, 3.0, 0.02):
        t = start + points
        dq = 2 * ALPHA * OMEGA * np.cos(OMEGA * t[:, None] + np.arange(N) * BETA)
        window.push_reference(start, points, serpenoid(t), dq)
        messages.append((np.round(t * 1e9).astype(np.int64), serpenoid(t), dq))
    knots, positions, velocities = trajectory_sampling.followed_points(messages)
    report = TrajectoryReference(knots, positions, velocities)
    at = np.linspace(0.1, 2.9, 1001)
    live = window.reference_at(at)
    np.testing.assert_allclose(report.at(np.round(at * 1e9).astype(np.int64)), live, atol=1e-9)
    assert np.abs(live - serpenoid(at)).max() < 1e-5
