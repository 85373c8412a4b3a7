"""The friction estimator against recorded simulator runs of known grounds.

The data are what /joint_states carries (positions at 100 Hz, velocities and efforts
the means over the 10 physics steps before each sample, as sim_node publishes them:
``joint_states_of``) from the servo-mode simulator (PD servos tracking a serpenoid; Störmer-Verlet at
1 kHz); the estimator predicts the torques through the kinematic mode's RK4 on a
2 ms grid from a spline of the samples, so the two agree only when the ground is the
one the data came from.
"""
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import joint_states_of, simulate
from snake_sim.core.servo import ServoModel
from snake_sim.core.terrain import (
    FrictionEstimate,
    JointStateWindow,
    OdometryChain,
    estimate_coulomb_friction,
    estimate_status,
    estimate_viscous_friction,
    model_odometry,
)

DESCRIPTION = load_description()
MODEL = SnakeModel.from_description(DESCRIPTION)
GAIT = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=3.0)
WINDOW_S = 8.0          # s, 3.8 gait periods; the first 1 s is the estimator's burn-in
SAMPLE_EVERY = 10       # 1 kHz physics -> 100 Hz joint states


def servo_run(surface: str, gait: SerpenoidParams, duration_s: float):
    """(the 1 kHz trajectory, (t s, q rad, dq rad/s, tau N*m) at 100 Hz) of a servo-mode
    run on ``surface``."""
    ground = DESCRIPTION.surface(surface)
    run = simulate(MODEL, FrictionModel(c_t=ground.c_t, c_n=ground.c_n), gait,
                   duration=duration_s, dt=1e-3, mode='servo',
                   servo=ServoModel.from_description(DESCRIPTION), record=True)
    return run.trajectory, joint_states_of(run.trajectory, SAMPLE_EVERY)


def joint_states(surface: str, gait: SerpenoidParams = GAIT):
    """(t s, q rad, dq rad/s, tau N*m) at 100 Hz of a servo-mode run on ``surface``."""
    return servo_run(surface, gait, WINDOW_S)[1]


@pytest.fixture(scope='module', params=['paper_efficient', 'low_ratio', 'paper_fig3'])
def recorded(request):
    return request.param, joint_states(request.param)


@pytest.mark.slow
def test_the_ground_the_data_came_from_is_found(recorded):
    surface, (t, q, dq, tau) = recorded
    truth = DESCRIPTION.surface(surface)
    # The search starts from the default ground, not from the answer.
    found = estimate_viscous_friction(MODEL, t, q, dq, tau, initial=(1.0, 10.0))
    print(f'{surface}: C_T {found.c_t / truth.c_t - 1:+.2%}, C_N {found.c_n / truth.c_n - 1:+.2%}'
          f', R^2 {found.r_squared:.6f}')
    assert found.success, found.message
    assert found.c_t == pytest.approx(truth.c_t, rel=0.02), found
    assert found.c_n == pytest.approx(truth.c_n, rel=0.02), found
    assert found.ratio == pytest.approx(truth.c_t / truth.c_n, rel=0.02)
    assert found.r_squared > 0.999 and found.c_n_relative_std < 0.01


@pytest.mark.slow
def test_effort_noise_of_five_percent_of_the_rms_torque(recorded):
    surface, (t, q, dq, tau) = recorded
    truth = DESCRIPTION.surface(surface)
    noise = np.random.default_rng(7).normal(0.0, 0.05 * np.sqrt(np.mean(tau ** 2)), tau.shape)
    found = estimate_viscous_friction(MODEL, t, q, dq, tau + noise)
    assert found.c_t == pytest.approx(truth.c_t, rel=0.05), found
    assert found.c_n == pytest.approx(truth.c_n, rel=0.05), found
    # The reported uncertainty covers the error it made (3 sigma).
    assert abs(found.c_n / truth.c_n - 1.0) < 3.0 * found.c_n_relative_std + 1e-3, found
    assert 0.99 < found.r_squared < 1.0


@pytest.mark.slow
def test_efforts_twenty_ms_behind_their_positions(recorded):
    """Issue 13's latency case: each joint state carries the efforts of 20 ms (two
    samples) before its positions (a torque sensor's latency; a delay of whole messages
    moves their stamps with them and changes nothing, the windows go by stamps). The
    degradation (pytest -s prints it): C_T +11.7 %, C_N +2.3 % on paper_efficient; C_T
    +55.7 % on low_ratio (its C_T is small beside the inertial torques a 20 ms shift
    misplaces); C_N +15.5 % on paper_fig3; and R^2 stays above 0.99, so the fit cannot
    tell: a robot's torque latency must be measured and taken out of the stamps."""
    surface, (t, q, dq, tau) = recorded
    truth = DESCRIPTION.surface(surface)
    lag = 2
    found = estimate_viscous_friction(MODEL, t[lag:], q[lag:], dq[lag:], tau[:-lag])
    print(f'{surface}, efforts 20 ms late: C_T {100 * (found.c_t / truth.c_t - 1):+.1f} %, '
          f'C_N {100 * (found.c_n / truth.c_n - 1):+.1f} %, ratio '
          f'{100 * (found.ratio / truth.ratio - 1):+.1f} %, R^2 {found.r_squared:.4f}')
    assert found.c_t == pytest.approx(truth.c_t, rel=0.7), found
    assert found.c_n == pytest.approx(truth.c_n, rel=0.2), found
    assert found.r_squared > 0.99


@pytest.mark.slow
def test_coulomb_friction_is_found_on_coulomb_ground():
    """Issue 13: with friction:=coulomb data (the simulator's regularised Coulomb friction on
    paper_efficient: mu_T 0.1, mu_N 1), mu_T and mu_N within 15 % (measured 0.1 % and
    0.4 %); the search starts from (0.3, 0.5), not from the answer."""
    ground = DESCRIPTION.surface('paper_efficient')
    run = simulate(MODEL, FrictionModel.from_surface(ground, kind='coulomb'), GAIT,
                   duration=WINDOW_S, dt=1e-3, mode='servo',
                   servo=ServoModel.from_description(DESCRIPTION), record=True)
    t, q, dq, tau = joint_states_of(run.trajectory, SAMPLE_EVERY)
    found = estimate_coulomb_friction(MODEL, t, q, dq, tau, initial=(0.3, 0.5))
    print(f'Coulomb: mu_T {found.c_t:.4f} mu_N {found.c_n:.4f} (true {ground.mu_t}, '
          f'{ground.mu_n}), R^2 {found.r_squared:.6f}, {found.evaluations} model runs')
    assert found.kind == 'coulomb' and found.success and found.r_squared > 0.99
    assert found.c_t == pytest.approx(ground.mu_t, rel=0.15)
    assert found.c_n == pytest.approx(ground.mu_n, rel=0.15)
    assert found.ratio == pytest.approx(ground.mu_t / ground.mu_n, rel=0.15)


@pytest.mark.slow
def test_a_wrong_ground_explains_the_torques_worse():
    t, q, dq, tau = joint_states('low_ratio')
    found = estimate_viscous_friction(MODEL, t, q, dq, tau)
    wrong = estimate_viscous_friction(MODEL, t, q, dq, joint_states('paper_fig3')[3])
    assert found.rms_residual < 0.1 * wrong.rms_residual, (found, wrong)


@pytest.mark.parametrize('change, message', [
    (lambda t, q, dq, tau: (t, q, dq, np.where(np.arange(tau.size).reshape(tau.shape) == 5,
                                                 np.nan, tau)), 'efforts: 1 values not finite'),
    (lambda t, q, dq, tau: (t, np.zeros_like(q), np.zeros_like(dq), tau), 'do not move'),
    (lambda t, q, dq, tau: (t[:50], q[:50], dq[:50], tau[:50]), 'a longer window'),
    (lambda t, q, dq, tau: (t, q[:, :-1], dq[:, :-1], tau[:, :-1]), 'the model has 8'),
    (lambda t, q, dq, tau: (t[::-1], q, dq, tau), 'times must increase'),
])
def test_a_window_that_cannot_be_fitted_says_why(change, message):
    t = np.arange(0.0, 3.0, 0.01)
    q = 0.5 * np.sin(3.0 * t[:, None] + 0.8 * np.arange(8))
    dq = 1.5 * np.cos(3.0 * t[:, None] + 0.8 * np.arange(8))
    with pytest.raises(ValueError, match=message):
        estimate_viscous_friction(MODEL, *change(t, q, dq, np.ones_like(q)))


def pose_at(times, theta, x, y, when):
    return np.array([np.interp(when, times, v) for v in (theta, x, y)])


def crawl_against_truth(truth, gait, times, theta, x, y, start=2.0):
    """(true move m (2,), odometry's move m (2,), heading drift rad) over the whole gait
    periods from ``start`` s on (the predicted base starts from rest) to the odometry's
    end, the odometry's move in the frame of the true pose at ``start``."""
    end = start + np.floor((times[-1] - start) * gait.omega / (2 * np.pi)) * \
        2 * np.pi / gait.omega
    true_pose = [pose_at(truth['t'], truth['base_heading'], truth['base_x'], truth['base_y'], w)
                 for w in (start, end)]
    odom_pose = [pose_at(times, theta, x, y, w) for w in (start, end)]
    turn = true_pose[0][0] - odom_pose[0][0]
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    drift = abs((odom_pose[1][0] - odom_pose[0][0]) - (true_pose[1][0] - true_pose[0][0]))
    return (true_pose[1][1:] - true_pose[0][1:],
            rotation @ (odom_pose[1][1:] - odom_pose[0][1:]), drift)


@pytest.mark.slow
@pytest.mark.parametrize('gamma', [0.0, 0.2], ids=['straight', 'turning'])
def test_model_odometry_on_the_estimated_ground_follows_the_simulated_body(gamma):
    gait = SerpenoidParams(alpha=0.5, beta=0.8, gamma=gamma, omega=3.0)
    truth, (t, q, dq, tau) = servo_run('paper_efficient', gait, 12.0)
    found = estimate_viscous_friction(MODEL, t, q, dq, tau)
    odometry = model_odometry(MODEL, FrictionModel(c_t=found.c_t, c_n=found.c_n), t, q, dq)

    true_move, odom_move, drift = crawl_against_truth(truth, gait, odometry.t, odometry.theta,
                                                      odometry.x, odometry.y)
    travelled = np.linalg.norm(true_move)
    assert travelled > 0.1                                   # it got somewhere
    assert np.linalg.norm(odom_move) == pytest.approx(travelled, rel=0.03)
    assert np.linalg.norm(odom_move - true_move) < 0.03 * travelled
    drift_deg = np.degrees(drift)
    print(f"odometry {gamma}: distance error {np.linalg.norm(odom_move) / travelled - 1:+.4f}, "
          f"position error {np.linalg.norm(odom_move - true_move) / travelled:.4f}, "
          f"heading drift {drift_deg / travelled:.3f} deg/m over {travelled:.3f} m")
    assert drift_deg / travelled < 5.0, drift_deg


def test_the_window_goes_by_stamps_and_keeps_the_good_samples():
    window = JointStateWindow(window_s=1.0, period_s=0.5)
    ones = np.ones(8)
    for k in range(101):                                   # 1 s of 100 Hz stamps
        window.push(0.01 * k, ones, ones, np.nan * ones if k == 50 else ones)
    assert window.refused == 1 and 'non-finite' in window.last_refusal
    assert window.span_s == pytest.approx(1.0) and window.due()
    t, q, dq, tau = window.take()
    assert len(t) == 100 and q.shape == (100, 8) and np.all(np.isfinite(tau))
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    assert not window.due()                                # next one 0.5 s of stamps later
    for k in range(101, 151):
        window.push(0.01 * k, ones, ones, ones)
    assert window.due() and 1.0 <= window.span_s <= 1.0 + 0.02    # one missing sample
    window.push(0.2, ones, ones, ones)                     # stamps went back: a new window
    assert window.restarts == 1 and window.span_s == 0.0 and not window.due()
    with pytest.raises(ValueError, match='window_s must be > 0'):
        JointStateWindow(window_s=0.0, period_s=1.0)


def test_the_status_says_why_there_is_no_good_estimate():
    assert estimate_status(None, None) == ('no estimate', 'waiting for a full window of joint states')
    assert estimate_status(None, 'the joints do not move')[0] == 'no estimate'
    good = FrictionEstimate(1.0, 10.0, 0.01, 0.01, 0.999, 0.01, 500, 9, True, 'ok')
    assert estimate_status(good, None)[0] == 'ok'
    poor = FrictionEstimate(1.0, 10.0, 0.01, 0.01, 0.5, 0.01, 500, 9, True, 'ok')
    assert estimate_status(poor, None)[0] == 'poor fit'


@pytest.mark.slow
def test_chained_model_odometry_of_overlapping_windows_follows_the_simulated_body():
    # What terrain_estimator publishes on /odom/model: every 2 s, the model odometry of
    # the last 8 s on the ground just estimated, joined to what went out before.
    gait = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.2, omega=3.0)
    truth, (t, q, dq, tau) = servo_run('paper_efficient', gait, 20.0)
    chain = OdometryChain(sample_s=0.05, burn_in_s=1.0)
    published = []
    for end in np.arange(WINDOW_S, t[-1] + 1e-9, 2.0):
        window = (t > end - WINDOW_S - 1e-9) & (t <= end + 1e-9)
        found = estimate_viscous_friction(MODEL, *(x[window] for x in (t, q, dq, tau)))
        published.append(chain.extend(model_odometry(
            MODEL, FrictionModel(c_t=found.c_t, c_n=found.c_n), t[window], q[window],
            dq[window])))
    samples = np.concatenate(published)
    assert np.all(np.diff(samples[:, 0]) > 0) and chain.restarts == 0
    assert np.allclose(np.diff(samples[:, 0]), 0.05)          # one track, no seams in time
    # No jump at the seams: a step between samples is what the speed makes of 50 ms.
    steps = np.hypot(*np.diff(samples[:, 1:3], axis=0).T)
    assert steps.max() < 3 * np.median(steps)
    true_move, odom_move, drift = crawl_against_truth(truth, gait, *samples[:, [0, 3, 1, 2]].T)
    travelled = np.linalg.norm(true_move)
    drift_deg = np.degrees(drift)
    print(f'chained odometry over {travelled:.3f} m: distance error '
          f'{np.linalg.norm(odom_move) / travelled - 1:+.4f}, heading drift '
          f'{drift_deg / travelled:.3f} deg/m')
    assert travelled > 0.2
    assert np.linalg.norm(odom_move) == pytest.approx(travelled, rel=0.03)
    assert drift_deg / travelled < 5.0, drift_deg
