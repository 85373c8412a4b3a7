"""The dynamics core's figures are snake_energy's: the same numbers from the same samples.

A rollout averages chunk by chunk while it runs; the energy monitor and the bag
report compute their figures afterwards from joint states and a base pose
(REP-105). Fed the rollout's own samples, the monitor's function must give the
rollout's figures to rounding: one definition, two places it is evaluated.
"""
import math

import numpy as np
import pytest

from snake_description.description import load_description
from snake_energy.core import figures
from snake_energy.core.energy import energy_figures
from snake_gait.core import SerpenoidParams
from snake_sim.core import FrictionModel, ServoModel, SnakeModel
from snake_sim.core.rollout import simulate

DESCRIPTION = load_description()
SURFACE = DESCRIPTION.surface()
GAITS = {
    'straight': SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=3.0),
    'turning': SerpenoidParams(alpha=0.5, beta=0.9, gamma=0.15, omega=2.5),
}


def rollout(gait, mode):
    model = SnakeModel.from_description(DESCRIPTION)
    friction = FrictionModel.from_surface(SURFACE)
    servo = ServoModel.from_description(DESCRIPTION)
    return simulate(model, friction, gait, duration=6 * gait.period, mode=mode, servo=servo,
                    record=True)


@pytest.mark.parametrize('mode', ['kinematic', 'servo'])
@pytest.mark.parametrize('name', sorted(GAITS))
def test_monitor_figures_from_the_rollout_samples_equal_the_rollout_figures(name, mode):
    gait = GAITS[name]
    result = rollout(gait, mode)
    summary, trajectory = result.summary, result.trajectory
    t = trajectory['t']
    base_pose = np.column_stack([trajectory['base_x'], trajectory['base_y'], trajectory['base_heading']])
    monitor = energy_figures(
        t, trajectory['joint_velocities'], trajectory['joint_torques'], period_s=gait.period,
        skip_periods=2, base_t=t, base_pose=base_pose, joint_positions=trajectory['joint_positions'],
        link_length=DESCRIPTION.link.length, total_mass=DESCRIPTION.total_mass, c_t=SURFACE.c_t,
        gravity=DESCRIPTION.gravity)
    assert monitor.periods_averaged == summary['periods_averaged'] == 4
    assert monitor.window_start_s == pytest.approx(summary['window_start'], abs=1e-12)
    # The rollout interpolates the COM at the boundaries with its rates (cubic Hermite),
    # the monitor linearly: 1 ms apart they differ by ~1e-8 of the displacement.
    for key in ('speed', 'arc_speed', 'heading_rate'):
        assert getattr(monitor, key) == pytest.approx(summary[key], rel=1e-6, abs=1e-7), key
    # A joint-state record's efforts are interval means (the modules' FEEDBACK, the sim
    # node's /joint_states), so the record's work is mean effort times displacement per
    # interval; the rollout's samples are instants, integrated by the trapezoid: 1 ms
    # apart the two differ by < 0.1 %, and fed instants without positions the record's
    # rule is the rectangle rule, equal over whole periods.
    for key in ('power_in', 'cost_of_transport', 'tow_efficiency'):
        assert getattr(monitor, key) == pytest.approx(summary[key], rel=2e-3), key
    instants = energy_figures(t, trajectory['joint_velocities'], trajectory['joint_torques'],
                              period_s=gait.period, skip_periods=2)
    assert instants.power_in == pytest.approx(summary['power_in'], rel=1e-6)
    if name == 'turning':
        assert summary['arc_speed'] > summary['speed'] > 0      # a chord of the circle
        assert monitor.turning_radius == pytest.approx(summary['turning_radius'], rel=1e-6)
    else:
        assert math.isinf(summary['turning_radius']) and math.isinf(monitor.turning_radius)


def test_body_com_from_the_base_pose_is_the_simulated_com():
    result = rollout(GAITS['turning'], 'kinematic')
    trajectory = result.trajectory
    base_pose = np.column_stack([trajectory['base_x'], trajectory['base_y'], trajectory['base_heading']])
    com, heading = figures.body_com_and_heading(base_pose, trajectory['joint_positions'],
                                                DESCRIPTION.link.length)
    assert np.max(np.abs(com - np.column_stack([trajectory['com_x'], trajectory['com_y']]))) < 1e-12
    assert np.max(np.abs(heading - trajectory['heading'])) < 1e-12


def test_speed_is_net_displacement_over_whole_periods():
    """Against the COM track itself: (COM at the window end - at its start) / duration."""
    gait = GAITS['straight']
    result = rollout(gait, 'kinematic')
    t, trajectory = result.trajectory['t'], result.trajectory
    start, end = result.summary['window_start'], result.summary['window_end']
    x = np.interp([start, end], t, trajectory['com_x'])
    y = np.interp([start, end], t, trajectory['com_y'])
    assert result.summary['speed'] == pytest.approx(math.hypot(x[1] - x[0], y[1] - y[0]) / (end - start),
                                                    rel=1e-7)
