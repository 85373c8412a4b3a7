"""The figure definitions against closed-form cases (no ROS, no simulator)."""
import math

import numpy as np
import pytest

from snake_energy.core import figures

PERIOD = 2.0


@pytest.mark.parametrize('first, last, period, skip, expected', [
    (0.0, 10.0, 2.0, 2, (4.0, 10.0, 3)),
    (1.0, 9.5, 2.0, 2, (5.0, 9.0, 2)),
    (0.0, 5.0, 2.0, 2, (4.0, 5.0, 0)),     # less than a period after the skip
    (0.0, 3.0, 2.0, 2, (0.0, 3.0, 0)),     # nothing after the skip: the whole record
    (0.0, 3.0, None, 2, (0.0, 3.0, 0)),    # no period
    (0.0, 6.0, 2.0, 0, (0.0, 6.0, 3)),     # exactly three periods: not rounded down
])
def test_averaging_window_rule(first, last, period, skip, expected):
    assert figures.averaging_window(first, last, period, skip) == pytest.approx(expected)


def test_averaging_window_broadcasts_like_the_scalar_rule():
    firsts, lasts, periods = np.zeros(3), np.array([10.0, 5.0, 3.0]), np.array([2.0, 2.0, np.inf])
    start, end, count = figures.averaging_window(firsts, lasts, periods, 2)
    for k in range(3):
        scalar = figures.averaging_window(0.0, lasts[k], None if np.isinf(periods[k]) else periods[k], 2)
        assert (start[k], end[k], count[k]) == pytest.approx(scalar)


def test_window_mean_is_the_interpolant_integral():
    t = np.array([0.0, 1.0, 3.0, 4.0])
    y = np.array([0.0, 2.0, 2.0, 0.0])
    # Piecewise-linear area over [0.5, 3.5]: 0.75 + 4 + 0.75 (hand computed).
    assert figures.window_integral(t, y, 0.5, 3.5) == pytest.approx(5.5)
    assert figures.window_mean(t, y, 0.5, 3.5) == pytest.approx(5.5 / 3.0)
    columns = figures.window_mean(t, np.column_stack([y, 2 * y]), 0.5, 3.5)
    assert columns == pytest.approx([5.5 / 3.0, 11.0 / 3.0])


def test_interval_mean_weights_each_sample_by_the_interval_it_ends():
    t = np.array([0.0, 1.0, 3.0, 4.0])
    y = np.array([9.0, 2.0, 1.0, 4.0])      # y[k]: the mean over (t[k-1], t[k]]
    # over [0.5, 3.5]: 2 * 0.5 + 1 * 2 + 4 * 0.5 (the first sample's interval is empty)
    assert figures.interval_integral(t, y, 0.5, 3.5) == pytest.approx(5.0)
    assert figures.interval_mean(t, np.column_stack([y, -y]), 0.5, 3.5) == \
        pytest.approx([5.0 / 3.0, -5.0 / 3.0])


def test_interval_means_of_a_jittered_record_give_the_true_mean_where_the_trapezoid_does_not():
    # A loop that catches up after each late cycle: a short interval follows a long one,
    # and what a short one holds is the transient of the setpoint that just landed.
    gaps = np.tile([0.018, 0.002], 200)
    t = np.concatenate(([0.0], np.cumsum(gaps)))
    means = np.concatenate(([0.0], np.tile([1.0, -5.0], 200)))   # W over each interval
    true_mean = (0.018 * 1.0 + 0.002 * -5.0) / 0.020
    assert figures.interval_mean(t, means, 0.0, t[-1]) == pytest.approx(true_mean)
    assert abs(figures.window_mean(t, means, 0.0, t[-1]) - true_mean) > 1.0


def straight_track(speed, sway, heading_swing, direction=0.0, periods=4, samples=400):
    """COM moving at ``speed`` along ``direction`` with a lateral sway and a heading that
    swings in step with it (as a serpenoid's mean link heading does)."""
    t = np.linspace(0.0, periods * PERIOD, periods * samples + 1)
    phase = 2 * math.pi * t / PERIOD
    along, across = speed * t + 0.2 * sway * np.sin(2 * phase), sway * np.sin(phase)
    c, s = math.cos(direction), math.sin(direction)
    xy = np.column_stack([c * along - s * across, s * along + c * across])
    return t, xy, direction + heading_swing * np.cos(phase)


@pytest.mark.parametrize('direction', [0.0, 2.0, -2.5])
def test_speed_is_the_net_displacement_signed_toward_the_head(direction):
    t, xy, heading = straight_track(0.08, 0.03, 0.33, direction)
    boundaries = np.arange(5) * PERIOD
    motion = figures.locomotion_from_samples(t, xy, heading, boundaries)
    assert motion['speed'] == pytest.approx(0.08, rel=1e-9)
    assert motion['arc_speed'] == pytest.approx(0.08, rel=1e-9)
    assert motion['heading_rate'] == pytest.approx(0.0, abs=1e-12)
    assert math.isinf(motion['turning_radius'])
    # Moving tail first: the same displacement against the heading is negative.
    backwards = figures.locomotion_from_samples(t, xy, heading + math.pi, boundaries)
    assert backwards['speed'] == pytest.approx(-0.08, rel=1e-9)
    assert backwards['arc_speed'] == pytest.approx(-0.08, rel=1e-9)


def test_the_mean_of_the_velocity_along_the_heading_is_biased_and_this_is_not():
    """The defect of issue 11: projecting the COM velocity on a heading that swings with
    the lateral velocity overstates the speed; the net displacement does not."""
    t, xy, _ = straight_track(0.08, 0.03, 0.0)
    phase = 2 * math.pi * t / PERIOD
    heading = 0.33 * np.cos(phase)       # in phase with the lateral velocity
    velocity = np.gradient(xy, t, axis=0)
    projected = np.mean(velocity[:, 0] * np.cos(heading) + velocity[:, 1] * np.sin(heading))
    motion = figures.locomotion_from_samples(t, xy, heading, np.arange(5) * PERIOD)
    assert projected > 1.05 * motion['speed']
    assert motion['speed'] == pytest.approx(0.08, rel=1e-9)


def test_circle_arc_speed_heading_rate_and_radius():
    radius, yaw_rate = 0.5, 0.2
    t = np.linspace(0.0, 6 * PERIOD, 6001)
    angle = yaw_rate * t
    xy = np.column_stack([radius * np.sin(angle), radius * (1 - np.cos(angle))])
    boundaries = np.arange(1, 6) * PERIOD
    motion = figures.locomotion_from_samples(t, xy, angle, boundaries)
    span = boundaries[-1] - boundaries[0]
    chord = 2 * radius * math.sin(yaw_rate * PERIOD / 2)
    assert motion['arc_speed'] == pytest.approx(chord / PERIOD, rel=1e-5)
    assert motion['speed'] == pytest.approx(2 * radius * math.sin(yaw_rate * span / 2) / span, rel=1e-5)
    assert motion['heading_rate'] == pytest.approx(yaw_rate, rel=1e-9)
    assert motion['turning_radius'] == pytest.approx(chord / PERIOD / yaw_rate, rel=1e-5)
    mirrored = figures.locomotion_from_samples(t, xy * [1, -1], -angle, boundaries)
    assert mirrored['heading_rate'] == pytest.approx(-yaw_rate)
    assert mirrored['turning_radius'] == pytest.approx(-motion['turning_radius'])
    assert mirrored['speed'] == pytest.approx(motion['speed'])


def test_locomotion_broadcasts_over_a_batch():
    com = np.array([[[0, 0], [1, 0], [2, 0]], [[0, 0], [0, 1], [0, 2]]], dtype=float)
    heading = np.array([[0.0, 0.0, 0.0], [math.pi / 2] * 3])
    motion = figures.locomotion(com, heading, np.array([4.0, 2.0]))
    assert motion['speed'] == pytest.approx([0.5, 1.0])


def test_cost_of_transport_and_tow_efficiency():
    assert figures.cost_of_transport(0.9, 3.6, 0.08, 9.80665) == pytest.approx(0.9 / (3.6 * 9.80665 * 0.08))
    assert figures.cost_of_transport(0.9, 3.6, -0.08, 9.80665) == pytest.approx(0.9 / (3.6 * 9.80665 * 0.08))
    assert math.isnan(figures.cost_of_transport(0.9, 3.6, 0.0, 9.80665))
    assert figures.tow_efficiency(0.9, 3.6, 0.08, c_t=1.0) == pytest.approx(3.6 * 0.08 ** 2 / 0.9)
    assert figures.tow_efficiency(0.9, 3.6, 0.08, mu_t=0.1, gravity=9.8) == pytest.approx(
        0.1 * 3.6 * 9.8 * 0.08 / 0.9)
    assert math.isnan(figures.tow_efficiency(0.0, 3.6, 0.08, c_t=1.0))
    with pytest.raises(ValueError):
        figures.tow_power(3.6, 0.08)
    assert figures.loss_ratio(0.85, 0.217) == pytest.approx(0.85 / 0.217)


def test_body_com_and_heading_of_straight_and_bent_chains():
    com, heading = figures.body_com_and_heading([1.0, 2.0, 0.0], np.zeros(8), 0.1)
    assert com == pytest.approx([1.0 + 0.45, 2.0]) and heading == pytest.approx(0.0)
    # Two links, the second turned by 90 degrees: CMs at (0.05, 0) and (0.1, 0.05).
    com, heading = figures.body_com_and_heading([0.0, 0.0, 0.0], [math.pi / 2], 0.1)
    assert com == pytest.approx([0.075, 0.025]) and heading == pytest.approx(math.pi / 4)
    # Rotating the base rotates everything about the tail tip.
    yaw = 0.7
    rotated, heading = figures.body_com_and_heading([0.0, 0.0, yaw], [math.pi / 2], 0.1)
    c, s = math.cos(yaw), math.sin(yaw)
    assert rotated == pytest.approx([c * 0.075 - s * 0.025, s * 0.075 + c * 0.025])
    assert heading == pytest.approx(yaw + math.pi / 4)
