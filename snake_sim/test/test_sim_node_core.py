"""The sim node's ROS-free parts: trajectory buffer, pacer, settings, energy ledger."""
import math

import numpy as np
import pytest

from snake_description.description import DescriptionError, load_description
from snake_energy.core.energy_ledger import EnergyLedger, window_means
from snake_sim.core.pacing import RealTimePacer
from snake_sim.core.sim_settings import SimSettings
from snake_sim.core.trajectory_buffer import ReferenceStatus, TrajectoryBuffer, TrajectoryError

NAMES = ('joint_1', 'joint_2', 'joint_3')
HERE = np.array([0.1, -0.2, 0.3])   # the "measured" pose handed to sample()


def buffer(timeout_s=0.5, **kwargs):
    return TrajectoryBuffer(NAMES, timeout_s=timeout_s, **kwargs)


def ramp_points(t0=0.0, slope=(1.0, 2.0, -1.0), times=(0.0, 0.1, 0.2)):
    """Positions slope * t at the given times; velocities omitted."""
    times = np.asarray(times)
    return times, (np.asarray(times)[:, None] + t0) * np.asarray(slope)


# -- trajectory buffer --------------------------------------------------------
def test_linear_interpolation_and_velocity_from_slope():
    buf = buffer()
    times, q = ramp_points()
    buf.accept(1.0, NAMES, times, q, start_s=1.0)
    ref = buf.sample([1.0, 1.05, 1.13], HERE)
    assert ref.status is ReferenceStatus.TRACKING
    np.testing.assert_allclose(ref.q, np.array([[0.0], [0.05], [0.13]]) * [1.0, 2.0, -1.0])
    np.testing.assert_allclose(ref.dq, np.tile([1.0, 2.0, -1.0], (3, 1)))


def test_points_with_velocities_are_joined_by_cubic_hermite_segments():
    from scipy.interpolate import CubicHermiteSpline
    times = np.array([0.0, 0.2, 0.25, 0.5])
    rng = np.random.default_rng(1)
    q, dq = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    buf = buffer()
    buf.accept(0.0, NAMES, times, q, dq, start_s=0.0)
    when = np.linspace(0.0, 0.5, 37)
    ref = buf.sample(when, HERE)
    spline = CubicHermiteSpline(times, q, dq, axis=0)
    np.testing.assert_allclose(ref.q, spline(when), atol=1e-12)
    np.testing.assert_allclose(ref.dq, spline(when, 1), atol=1e-12)


def test_a_gap_of_lost_messages_follows_the_gait_not_its_chord():
    """Two gait points 0.2 s apart (nine 50 Hz messages lost) around a peak, omega 3 rad/s."""
    omega, amplitude = 3.0, 1.4
    knots = math.pi / 2 / omega + np.array([-0.1, 0.1])
    q = amplitude * np.sin(omega * knots)[:, None] * np.ones(3)
    dq = amplitude * omega * np.cos(omega * knots)[:, None] * np.ones(3)
    when = np.linspace(*knots, 21)
    exact = amplitude * np.sin(omega * when)
    cubic, linear = buffer(timeout_s=5.0), buffer(timeout_s=5.0)
    cubic.accept(0.0, NAMES, knots, q, dq, start_s=0.0)
    linear.accept(0.0, NAMES, knots, q, start_s=0.0)
    cubic_error = np.max(np.abs(cubic.sample(when, HERE).q[:, 0] - exact))
    linear_error = np.max(np.abs(linear.sample(when, HERE).q[:, 0] - exact))
    assert cubic_error < 1e-3 and linear_error > 0.05   # the chord misses the peak by A(1-cos 0.3)


def test_joint_names_in_another_order_are_mapped():
    buf = buffer()
    buf.accept(0.0, ('joint_3', 'joint_1', 'joint_2'), [0.0], [[3.0, 1.0, 2.0]], start_s=0.0)
    np.testing.assert_allclose(buf.sample([0.0], HERE).q, [[1.0, 2.0, 3.0]])


def test_zero_stamp_starts_on_receipt_and_first_point_ahead_starts_from_pose():
    buf = buffer()
    buf.accept(2.0, NAMES, [0.1], [[1.0, 1.0, 1.0]], current_positions=HERE)
    ref = buf.sample([2.0, 2.05, 2.1], HERE)
    np.testing.assert_allclose(ref.q[0], HERE)
    np.testing.assert_allclose(ref.q[1], (HERE + 1.0) / 2)
    np.testing.assert_allclose(ref.q[2], [1.0, 1.0, 1.0])


def test_new_trajectory_replaces_the_old_from_its_first_point():
    buf = buffer()
    buf.accept(0.0, NAMES, [0.0, 1.0], [[0.0] * 3, [1.0] * 3], start_s=0.0)
    buf.accept(0.1, NAMES, [0.0, 1.0], [[5.0] * 3, [5.0] * 3], start_s=0.5)
    ref = buf.sample([0.1, 0.25, 0.6], HERE)
    # the old point at 0 stays; from it the reference runs straight to the new first point
    np.testing.assert_allclose(ref.q[:, 0], [1.0, 2.5, 5.0])


def test_past_the_last_point_holds_it_then_goes_stale_and_holds_the_pose():
    buf = buffer(timeout_s=0.5)
    times, q = ramp_points()
    buf.accept(0.0, NAMES, times, q, start_s=0.0)
    ended = buf.sample([0.3], HERE)
    assert ended.status is ReferenceStatus.ENDED
    np.testing.assert_allclose(ended.q[0], q[-1])
    np.testing.assert_allclose(ended.dq[0], 0.0)
    stale = buf.sample([0.45, 0.55], HERE)
    assert stale.status is ReferenceStatus.STALE and buf.stale_events == 1
    np.testing.assert_allclose(stale.q[1], HERE)
    later = buf.sample([0.7], HERE + 1.0)        # the hold pose is kept, not re-read
    np.testing.assert_allclose(later.q[0], HERE)
    buf.accept(0.8, NAMES, times, q, start_s=0.8)
    assert buf.sample([0.85], HERE).status is ReferenceStatus.TRACKING


def test_a_step_at_the_last_point_is_the_last_point_not_the_hold():
    # Step k of 1 ms runs at k * 0.001 s, which for k = 8040 rounds past 8.04: the
    # trajectory ending at 8.04 s must still give its last point's velocity there,
    # and the command timeout must not start one rounding early.
    buf = buffer(timeout_s=0.04)
    times = np.array([0.0, 0.04])
    q, dq = np.array([[0.0] * 3, [0.04] * 3]), np.ones((2, 3))
    buf.accept(8.0, NAMES, times, q, dq, start_s=8.0)
    step_time = 8040 * 0.001
    assert step_time > 8.04
    at_end = buf.sample([step_time], HERE)
    assert at_end.status is ReferenceStatus.TRACKING
    np.testing.assert_allclose(at_end.dq[0], 1.0)
    np.testing.assert_allclose(at_end.q[0], 0.04)
    assert buf.sample([8.0401], HERE).status is ReferenceStatus.STALE


def test_no_input_holds_the_initial_pose():
    ref = buffer().sample([0.0, 0.001], HERE)
    assert ref.status is ReferenceStatus.NO_INPUT
    np.testing.assert_allclose(ref.q, [HERE, HERE])
    np.testing.assert_allclose(ref.dq, 0.0)


def test_emergency_stop_latches_until_enabled_and_drops_the_old_trajectory():
    buf = buffer(timeout_s=10.0)
    times, q = ramp_points(times=(0.0, 5.0))
    buf.accept(0.0, NAMES, times, q, start_s=0.0)
    buf.emergency_stop()
    buf.accept(0.1, NAMES, times, q, start_s=0.1)    # ignored while stopped
    assert buf.sample([0.2], HERE).status is ReferenceStatus.ESTOP
    buf.set_enabled(False)
    assert buf.sample([0.3], HERE).status is ReferenceStatus.ESTOP   # still latched
    buf.set_enabled(True)
    assert buf.sample([0.4], HERE).status is ReferenceStatus.NO_INPUT
    buf.set_enabled(False)
    assert buf.sample([0.5], HERE).status is ReferenceStatus.DISABLED


def test_points_beyond_the_limit_are_clipped_and_counted():
    buf = buffer(position_limit=1.0)
    buf.accept(0.0, NAMES, [0.0, 0.1], [[2.0, 0.0, -3.0], [0.0, 0.0, 0.0]], start_s=0.0)
    np.testing.assert_allclose(buf.sample([0.0], HERE).q, [[1.0, 0.0, -1.0]])
    assert buf.clipped_points == 1


def test_a_stream_of_trajectories_sets_how_far_a_follower_may_run_ahead():
    """Streamed at 50 Hz, 0.5 s each: the follower may run two intervals past the newest
    one's start (40 ms), not to its end; a revised prediction (the gait's start) then
    finds the body at most that far along the old one."""
    buf = buffer()
    times, q = ramp_points(times=np.linspace(0.0, 0.5, 26))
    horizons = []
    for k in range(5):
        buf.accept(0.02 * k, NAMES, times, q, start_s=0.02 * k)
        horizons.append(buf.stream_horizon_s)
    assert horizons[:2] == [None, None]                     # no pace from fewer than three
    assert horizons[2:] == pytest.approx([0.08, 0.10, 0.12])
    assert buf.end_s == pytest.approx(0.58)
    buf.accept(0.0, NAMES, times, q, start_s=0.05)          # an older start: not the pace
    assert buf.stream_horizon_s == pytest.approx(0.12)
    buf.emergency_stop()
    buf.set_enabled(True)                                   # a new stream after an e-stop
    assert buf.stream_horizon_s is None


def test_a_stream_is_paced_at_the_senders_stamps_and_its_pace_can_be_dropped():
    """Stamps 50 ms behind their receipt (the sender's clock lags: a starved gait): the
    horizon follows the stamps, so the follower waits for the sender to catch up; a
    pace dropped (the follower waited in vain: the sender slowed down) is set again by
    three new trajectories."""
    buf = buffer()
    times, q = ramp_points(times=np.linspace(0.0, 0.5, 26))
    for k in range(4):
        buf.accept(0.02 * k + 0.05, NAMES, times, q, start_s=0.02 * k)
    assert buf.stream_horizon_s == pytest.approx(0.06 + 0.04)
    buf.forget_stream_pace()
    assert buf.stream_horizon_s is None
    for k in range(3):
        buf.accept(1.0 + 0.1 * k, NAMES, times, q, start_s=1.0 + 0.1 * k)
    assert buf.stream_horizon_s == pytest.approx(1.2 + 0.2)  # its new 10 Hz pace


def test_old_points_are_dropped_as_time_passes():
    buf = buffer(timeout_s=100.0)
    for k in range(50):
        buf.accept(0.02 * k, NAMES, [0.0, 0.2], np.zeros((2, 3)), start_s=0.02 * k)
        buf.sample([0.02 * k + 0.01], HERE)
    assert len(buf._points.times) < 5


@pytest.mark.parametrize('names, times, positions, message', [
    (('joint_1', 'joint_2'), [0.0], [[0.0, 0.0]], 'missing'),
    (NAMES + ('joint_9',), [0.0], [[0.0] * 4], 'unknown'),
    (NAMES, [], np.zeros((0, 3)), 'no points'),
    (NAMES, [0.0, 0.0], np.zeros((2, 3)), 'strictly increasing'),
    (NAMES, [0.0], [[0.0, math.nan, 0.0]], 'point 0: positions not finite'),
    (NAMES, [0.0], [[0.0, 0.0]], 'positions'),
])
def test_bad_trajectories_are_rejected_with_a_reason(names, times, positions, message):
    buf = buffer()
    with pytest.raises(TrajectoryError, match=message):
        buf.accept(0.0, names, times, positions, start_s=0.0)
    assert buf.rejected == 1 and message in buf.last_error


# -- pacer --------------------------------------------------------------------
def test_pacer_keeps_sim_time_on_the_wall_clock_and_measures_it():
    pacer = RealTimePacer(1e-3, 1.0)
    sim = 0.0
    for tick in range(300):                     # 3 s of 10 ms ticks
        wall = 0.01 * tick
        steps = pacer.steps_due(wall, sim)
        sim += steps * 1e-3
        pacer.record(wall, sim, busy_s=0.002)
    assert sim == pytest.approx(2.99, abs=1.5e-3)
    assert pacer.measured_real_time_factor == pytest.approx(1.0, rel=1e-2)
    assert pacer.load == pytest.approx(0.2, rel=1e-2)
    assert pacer.overruns == 0


def test_pacer_catches_up_in_batches_and_gives_up_time_beyond_the_lag_limit():
    pacer = RealTimePacer(1e-3, 2.0, max_lag_s=0.1, max_batch_s=0.04)
    assert pacer.steps_due(0.0, 0.0) == 0
    assert pacer.steps_due(0.03, 0.0) == 40          # owed 0.06 s: one batch of 0.04 s
    assert pacer.steps_due(0.03, 0.04) == 20         # the rest on the next tick
    assert pacer.overruns == 0
    assert pacer.steps_due(1.0, 0.06) == 40          # owed 1.94 s: all but 0.1 s given up
    assert pacer.overruns == 1 and pacer.behind_target_s == pytest.approx(1.84)
    assert pacer.anchor == pytest.approx((0.95, 0.06))   # the pace moved, not sim time
    assert pacer.steps_due(1.0, 0.1) == 40
    with pytest.raises(ValueError, match='real_time_factor'):
        pacer.set_real_time_factor(0.0)


def test_a_machine_too_slow_for_the_pace_runs_slower_steadily():
    """Asked 20x, able to do 2x: every tick runs a full batch, sim time advances in
    whole steps only (never skipped), one overrun for the whole slow stretch."""
    pacer = RealTimePacer(1e-3, 20.0, max_lag_s=1.0, max_batch_s=0.05)
    wall, sim = 0.0, 0.0
    for _ in range(400):
        steps = pacer.steps_due(wall, sim)
        sim += steps * 1e-3
        wall += 0.025                                 # each batch of 50 steps takes 25 ms
        pacer.record(wall, sim, busy_s=0.025)
    assert sim == pytest.approx(399 * 0.05)          # the first tick anchors the pace
    assert pacer.measured_real_time_factor == pytest.approx(2.0, rel=1e-2)
    assert pacer.overruns == 1 and pacer.lagging


# -- settings -----------------------------------------------------------------
def test_settings_build_the_overridden_model_and_surface():
    settings = SimSettings.from_mapping({'links': 5, 'link_length': 0.2, 'c_t': 2.0,
                                         'surface': 'paper_fig3', 'publish_rate_hz': 50})
    robot = settings.robot(load_description())
    assert robot.n_links == 5 and robot.link.length == 0.2
    surface = settings.ground(robot)
    assert (surface.c_t, surface.c_n) == (2.0, 20.0)
    assert settings.steps_per_publish == 20 and settings.dt == 1e-3
    assert settings.stepper(robot).n_joints == 4


@pytest.mark.parametrize('values, message', [
    ({'publish_rate_hz': 300.0}, 'must divide'),
    ({'friction': 'sticky'}, 'friction'),
    ({'links': 1}, 'links'),
    ({'real_time_factor': 0.0}, 'real_time_factor'),
    ({'physics_rate_hz': math.inf}, 'physics_rate_hz'),
    ({'typo': 1.0}, 'unknown'),
])
def test_bad_settings_name_the_parameter(values, message):
    with pytest.raises(ValueError, match=message):
        SimSettings.from_mapping(values)


def test_unknown_surface_is_a_description_error():
    settings = SimSettings.from_mapping({'surface': 'ice'})
    with pytest.raises(DescriptionError, match='ice'):
        settings.ground(load_description())


# -- energy ledger ------------------------------------------------------------
def test_ledger_integrates_and_window_means_recover_averages():
    ledger = EnergyLedger()
    rows = []
    for t in np.arange(0.0, 10.0, 0.01):
        ledger.add(t, 2.0 + math.sin(3 * t), 1.5, 0.5 + 0.1 * t)
        rows.append((t, ledger.input_energy, ledger.dissipated_energy,
                     ledger.kinetic_energy_integral))
    p_in, p_loss, kinetic = window_means(rows[::20], 2.0, 2.0 + 2 * math.pi / 3 * 2)
    assert p_in == pytest.approx(2.0, rel=1e-3)         # the sine averages out
    assert p_loss == pytest.approx(1.5, rel=1e-9)
    assert kinetic == pytest.approx(0.5 + 0.1 * (2.0 + 2 * math.pi / 3), rel=1e-4)
    assert ledger.balance_residual == pytest.approx(
        ledger.input_energy - ledger.dissipated_energy - (ledger.kinetic_energy - 0.5))
    assert window_means(rows[:1], 0.0, 1.0) is None
    ledger.add(0.0, 1.0, 1.0, 1.0)                      # time went back: restart
    assert ledger.input_energy == 0.0 and ledger.balance_residual == 0.0
