"""snake_energy.core.energy against closed-form signals (no ROS, no simulator)."""
import math

import numpy as np
import pytest

from snake_energy.core.energy import (
    STANDARD_GRAVITY,
    EnergyFigures,
    RollingEnergyMonitor,
    averaging_window,
    detect_period,
    energy_figures,
    window_integral,
)

OMEGA = 3.0                      # rad/s
PERIOD = 2.0 * math.pi / OMEGA   # s


def sinusoidal_joints(t, amplitude_tau=2.0, amplitude_dq=1.5, lag=0.6, n=3, spread=0.4):
    """tau = A sin(wt + lag), dq = B sin(wt): mean power A B cos(lag) / 2 per joint."""
    phase = OMEGA * t[:, None] + spread * np.arange(n)
    return amplitude_dq * np.sin(phase), amplitude_tau * np.sin(phase + lag)


def test_mean_and_signed_work_match_closed_form():
    t = np.arange(0.0, 12.0, 0.01)
    dq, tau = sinusoidal_joints(t, spread=0.0)
    a, b, lag, n = 2.0, 1.5, 0.6, 3
    fig = energy_figures(t, dq, tau, period_s=PERIOD)
    assert fig.periods_averaged == int((12.0 - 0.01) / PERIOD) - 2
    assert fig.duration_s == pytest.approx(fig.periods_averaged * PERIOD)
    assert fig.power_in == pytest.approx(n * a * b * math.cos(lag) / 2, rel=1e-3)
    assert fig.power_per_joint == pytest.approx((a * b * math.cos(lag) / 2,) * n, rel=1e-3)
    # p = AB/2 (cos lag - cos theta): positive part over a cycle, per unit time
    positive_mean = a * b / 2 * (math.cos(lag) * (2 * math.pi - 2 * lag) + 2 * math.sin(lag)) \
        / (2 * math.pi)
    # the joints are in phase, so the summed power's positive part is n times one joint's
    assert fig.work_positive / fig.duration_s == pytest.approx(n * positive_mean, rel=2e-3)
    assert fig.work_negative <= 0
    assert (fig.work_positive + fig.work_negative) / fig.duration_s == \
        pytest.approx(fig.power_in, rel=1e-9)
    assert fig.power_in_peak == pytest.approx(n * a * b / 2 * (math.cos(lag) + 1), rel=1e-3)
    assert math.isnan(fig.speed) and math.isnan(fig.cost_of_transport)
    assert math.isnan(fig.tracking_error_rms)


def test_transient_in_skipped_periods_does_not_count():
    t = np.arange(0.0, 10.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    spoiled = tau.copy()
    spoiled[t < 2 * PERIOD - 0.01] *= 50.0  # the sample at the window start is kept
    clean = energy_figures(t, dq, tau, period_s=PERIOD)
    fig = energy_figures(t, dq, spoiled, period_s=PERIOD)
    assert fig.power_in == pytest.approx(clean.power_in, rel=1e-9)
    assert fig.window_start_s == pytest.approx(2 * PERIOD)
    whole = energy_figures(t, dq, spoiled)  # no period: whole record
    assert whole.periods_averaged == 0 and whole.duration_s == pytest.approx(t[-1])
    assert whole.power_in > 5 * clean.power_in


@pytest.mark.parametrize('first, last, period, skip, expected', [
    (0.0, 10.0, 2.0, 2, (4.0, 10.0, 3)),
    (1.0, 10.0, 2.0, 0, (1.0, 9.0, 4)),
    (0.0, 5.0, 2.0, 2, (4.0, 5.0, 0)),     # less than a period after the skip
    (0.0, 3.0, 2.0, 2, (0.0, 3.0, 0)),     # nothing after the skip: whole record
    (0.0, 3.0, None, 2, (0.0, 3.0, 0)),
    (0.0, 6.0, 2.0, 1, (2.0, 6.0, 2)),     # exactly whole periods
])
def test_averaging_window_rule(first, last, period, skip, expected):
    assert averaging_window(first, last, period, skip) == pytest.approx(expected)


def test_window_integral_is_exact_for_linear_signals():
    t = np.array([0.0, 0.3, 1.1, 2.0])
    y = np.column_stack([2.0 * t + 1.0, -t])
    # int_0.2^1.7 (2t + 1) dt = [t^2 + t] = (2.89 + 1.7) - (0.04 + 0.2)
    assert window_integral(t, y, 0.2, 1.7) == pytest.approx([4.35, -(1.7**2 - 0.2**2) / 2])


def test_speed_cost_of_transport_and_tow_efficiency():
    t = np.arange(0.0, 12.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    speed, sway = 0.12, 0.03
    com_xy = np.column_stack([speed * t, sway * np.sin(OMEGA * t)])
    mass, c_t = 3.6, 1.0
    fig = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t, com_xy=com_xy,
                         total_mass=mass, c_t=c_t)
    assert fig.speed == pytest.approx(speed, rel=1e-9)   # sway cancels over whole periods
    assert fig.heading_rate == pytest.approx(0.0, abs=1e-7)
    assert fig.cost_of_transport == pytest.approx(fig.power_in / (mass * STANDARD_GRAVITY * speed))
    assert fig.tow_efficiency == pytest.approx(c_t * mass * speed ** 2 / fig.power_in)
    no_ct = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t, com_xy=com_xy, total_mass=mass)
    assert math.isnan(no_ct.tow_efficiency) and math.isfinite(no_ct.cost_of_transport)


def test_circular_path_heading_rate_with_and_without_heading():
    t = np.arange(0.0, 20.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    radius, yaw_rate = 0.8, 0.15
    com_xy = np.column_stack([radius * np.sin(yaw_rate * t), radius * (1 - np.cos(yaw_rate * t))])
    chord_speed = 2 * radius * math.sin(yaw_rate * PERIOD / 2) / PERIOD
    from_chords = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t, com_xy=com_xy)
    # Along the path: the per-period chords (boundaries interpolated) ~ R * yaw rate.
    assert from_chords.arc_speed == pytest.approx(chord_speed, rel=1e-6)
    assert from_chords.arc_speed == pytest.approx(radius * yaw_rate, rel=1e-2)
    assert from_chords.heading_rate == pytest.approx(yaw_rate, rel=1e-5)
    assert from_chords.turning_radius == pytest.approx(radius, rel=1e-2)
    # Where it got to: the net chord over the whole periods, shorter on a circle.
    span = from_chords.duration_s
    start = from_chords.window_start_s
    net = 2 * radius * math.sin(yaw_rate * span / 2)
    assert from_chords.speed == pytest.approx(net / span, rel=1e-6)
    assert start == pytest.approx(2 * PERIOD)
    from_heading = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t, com_xy=com_xy,
                                  com_heading=np.angle(np.exp(1j * yaw_rate * t)))  # wrapped
    assert from_heading.heading_rate == pytest.approx(yaw_rate, rel=1e-5)
    assert from_heading.arc_speed == pytest.approx(chord_speed, rel=1e-6)
    assert from_heading.speed == pytest.approx(net / span, rel=1e-6)


def test_odometry_not_covering_the_window_gives_nan_speed():
    t = np.arange(0.0, 10.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    late = t > 6.0
    fig = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t[late],
                         com_xy=np.column_stack([t[late], 0 * t[late]]), total_mass=1.0)
    assert math.isnan(fig.speed) and math.isnan(fig.cost_of_transport)


def test_tracking_error_rms_and_percent():
    t = np.arange(0.0, 10.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    q_ref = np.sin(OMEGA * t)[:, None] * np.ones((1, 3))
    offset = np.array([0.03, -0.03, 0.03])
    fig = energy_figures(t, dq, tau, period_s=PERIOD, joint_positions=q_ref + offset,
                         joint_reference=q_ref, joint_amplitude=1.4)
    assert fig.tracking_error_rms == pytest.approx(0.03, rel=1e-9)
    assert fig.tracking_error_percent == pytest.approx(100 * 0.03 / 1.4, rel=1e-9)


def test_detect_period_with_noise_and_start_up_ramp():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 12.0, 1200))          # irregular stamps, ~100 Hz
    envelope = np.clip(t / 2.0, 0.0, 1.0)
    q = envelope[:, None] * 1.4 * np.sin(OMEGA * t[:, None] + 0.8 * np.arange(8))
    q += rng.normal(0.0, 0.02, q.shape)
    assert detect_period(t, q) == pytest.approx(PERIOD, rel=1e-3)
    assert detect_period(t, 0.001 * q) is None          # too small a swing: no gait
    assert detect_period(t[:50], q[:50]) is None        # less than two peaks


def test_rolling_monitor_matches_batch_figures_over_its_window():
    t = np.arange(0.0, 30.0, 0.01)
    dq, tau = sinusoidal_joints(t, n=8)
    q = np.cumsum(dq, axis=0) * 0.01
    monitor = RollingEnergyMonitor(10.0, total_mass=3.6, c_t=1.0)
    for k in range(len(t)):
        monitor.push_joint_state(t[k], q[k], dq[k], tau[k])
        monitor.push_odom(t[k], 0.1 * t[k], 0.0, 0.0)
    fig = monitor.figures()
    assert fig.period_s == pytest.approx(PERIOD, rel=5e-3)
    assert fig.periods_averaged == 4
    kept = t >= fig.window_start_s - 1e-9
    batch = energy_figures(t[kept], dq[kept], tau[kept], period_s=fig.period_s, skip_periods=0)
    assert fig.power_in == pytest.approx(batch.power_in, rel=1e-9)
    assert fig.speed == pytest.approx(0.1, rel=1e-9)
    power = (dq * tau).sum(axis=1)      # each sample's power over the interval it ends
    assert monitor.work_total == pytest.approx(np.dot(np.diff(t), power[1:]), rel=1e-9)


def test_rolling_monitor_restarts_when_time_goes_back():
    monitor = RollingEnergyMonitor(5.0, period_s=PERIOD)
    for k in range(100):
        monitor.push_joint_state(10.0 + 0.01 * k, [0.0], [1.0], [1.0])
    monitor.push_joint_state(0.0, [0.0], [1.0], [1.0])
    assert monitor.restarts == 1 and monitor.latest_time == 0.0
    assert monitor.work_total == 0.0
    assert monitor.figures() == EnergyFigures.empty(1)


@pytest.mark.parametrize('kwargs, message', [
    (dict(t=[0.0, 0.0, 1.0]), 'strictly increasing'),
    (dict(joint_efforts=np.zeros((3, 2))), 'differ'),
    (dict(period_s=-1.0), 'period_s'),
    (dict(com_t=[0.0, 1.0, 2.0]), 'both com_t and com_xy'),
    (dict(total_mass=0.0), 'total_mass'),
    (dict(joint_velocities=[[1.0], [math.nan], [1.0]]), 'non-finite'),
])
def test_bad_input_raises_a_clear_error(kwargs, message):
    args = dict(t=[0.0, 1.0, 2.0], joint_velocities=np.ones((3, 1)),
                joint_efforts=np.ones((3, 1)), period_s=None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        energy_figures(args.pop('t'), args.pop('joint_velocities'), args.pop('joint_efforts'),
                       **args)


def test_as_dict_is_json_ready():
    import json
    t = np.arange(0.0, 8.0, 0.01)
    dq, tau = sinusoidal_joints(t)
    values = energy_figures(t, dq, tau, period_s=PERIOD).as_dict()
    assert json.loads(json.dumps(values))['power_per_joint'] == pytest.approx(
        values['power_per_joint'])
