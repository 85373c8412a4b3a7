"""The terrain-adaptive efficient mode closing its loop on the simulator (issue 13), with
the ROS-free cores the nodes run: snake_sim's servo-mode rollouts and friction
estimator, snake_gait's gait commander and gait map (the nodes' wiring across
processes: test_terrain_node.py).

The snake crawls on low_ratio (C_T/C_N = 0.01) with the paper's gait (alpha 0.7, beta
0.8) at the held speed; the estimator reads its joint states (as /joint_states carries
them); the commander, in efficient mode on the default surface (C_T/C_N 0.1), takes the
estimate and picks the gait map's gait for it, which is crawled in turn. Power is
compared at the held speed (each run's P_in scaled to it by (V / v)^2, the tuner's and
the map's rule). The drop must be at least the map's predicted drop minus 10 %, and the
adapted gait must also beat the one efficient mode held for the old ground. Measured
(pytest -s): the estimate within 0.2 % of C_T, C_N; at 0.1 m/s the paper gait 1.135 W,
the adapted gait 0.01342 W, the map's prediction (scaled by C_N) 0.01356 W.
"""
import math

import pytest

from snake_description.description import load_description
from snake_gait.core.commander import GaitCommander
from snake_gait.core.gait_map import GaitMap
from snake_gait.core.serpenoid import SerpenoidParams
from snake_gait.core.settings import GaitSettings
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import joint_states_of, simulate
from snake_sim.core.servo import ServoModel
from snake_sim.core.terrain import estimate_viscous_friction

DESCRIPTION = load_description()
MODEL = SnakeModel.from_description(DESCRIPTION)
SERVO = ServoModel.from_description(DESCRIPTION)
GROUND = DESCRIPTION.surface('low_ratio')
HELD_SPEED = 0.1                 # m/s
PAPER_SHAPE = (0.7, 0.8)         # alpha, beta rad
SETTINGS = GaitSettings(shape_mode='alpha_beta_gamma', alpha=0.7, beta=0.8, gamma=0.0,
                        omega=1.0, a=0.0, b=0.0, c=0.0, rate_hz=50.0, horizon_s=0.5,
                        horizon_points=26, ramp_time_s=2.0, amplitude_rate=0.5,
                        omega_rate=2.0, cmd_vel_timeout_s=0.5, autostart=True,
                        gait_mode='efficient', target_speed=HELD_SPEED, surface='paper_efficient')


def crawl(gait: SerpenoidParams, periods: int = 5, record: bool = False):
    """A servo-mode run of ``gait`` on the low-ratio ground: (P_in W, speed m/s over the
    whole periods after the first two, 100 Hz joint states or None)."""
    run = simulate(MODEL, FrictionModel(c_t=GROUND.c_t, c_n=GROUND.c_n), gait,
                   duration=periods * gait.period, dt=1e-3, mode='servo', servo=SERVO,
                   skip_periods=2, record=record)
    states = joint_states_of(run.trajectory, 10) if record else None
    return run.summary['power_in'], run.summary['speed'], states


def at_held_speed(power: float, speed: float) -> float:
    return power * (HELD_SPEED / speed) ** 2


@pytest.mark.slow
def test_after_the_ground_changes_the_efficient_gait_takes_less_power_as_the_map_predicts():
    # The paper's gait at the held speed on the new ground (speed ~ omega: one correction).
    probe = SerpenoidParams(*PAPER_SHAPE, 0.0, 1.0)
    omega = HELD_SPEED / crawl(probe, periods=3)[1]
    paper = SerpenoidParams(*PAPER_SHAPE, 0.0, omega)
    paper_power, paper_speed, states = crawl(paper, record=True)
    assert paper_speed == pytest.approx(HELD_SPEED, rel=0.05)

    # What the joints tell of the ground (the estimator starts from the default ground).
    t, q, dq, tau = states
    window = t >= t[-1] - 8.0
    estimate = estimate_viscous_friction(MODEL, t[window], q[window], dq[window], tau[window])
    assert estimate.c_t == pytest.approx(GROUND.c_t, rel=0.1)
    assert estimate.c_n == pytest.approx(GROUND.c_n, rel=0.1)

    # The gait node's efficient mode, still on the default surface, follows it.
    commander = GaitCommander(DESCRIPTION, SETTINGS)
    before = commander.start(0.0).target
    decision = commander.ground_estimate(estimate.c_t, estimate.c_n, estimate.c_t_relative_std,
                                         estimate.c_n_relative_std, estimate.r_squared, 1.0)
    adapted = decision.target
    assert adapted is not None and commander.ground.source == 'terrain_estimator'
    adapted_power, adapted_speed, _ = crawl(adapted)
    # The gait efficient mode held before it knew the ground (the map's for C_T/C_N 0.1).
    before_power, before_speed, _ = crawl(before)

    gait_map = GaitMap.load()
    predicted = gait_map.predicted_power(estimate.ratio, HELD_SPEED, c_n=estimate.c_n)
    paper_at_v = at_held_speed(paper_power, paper_speed)
    adapted_at_v = at_held_speed(adapted_power, adapted_speed)
    predicted_drop = 1.0 - predicted / paper_at_v
    measured_drop = 1.0 - adapted_at_v / paper_at_v
    print(f'ground C_T {estimate.c_t:.4g} C_N {estimate.c_n:.4g} 1/s (true {GROUND.c_t:g}, '
          f'{GROUND.c_n:g}); gait before: alpha {before.alpha:.3f} beta {before.beta:.3f}, '
          f'adapted: alpha {adapted.alpha:.3f} beta {adapted.beta:.3f} omega '
          f'{adapted.omega:.3f}; at {HELD_SPEED} m/s: paper gait {paper_at_v:.5f} W '
          f'(omega {omega:.3f}), adapted {adapted_at_v:.5f} W (speed {adapted_speed:.4f} m/s), '
          f'map {predicted:.5f} W; drop measured {100 * measured_drop:.1f} %, predicted '
          f'{100 * predicted_drop:.1f} %; the gait for the old ground: '
          f'{at_held_speed(before_power, before_speed):.5f} W (it crawled {before_speed:.4f} m/s)')
    assert adapted_speed == pytest.approx(HELD_SPEED, rel=0.1)     # the map's speed calibration
    assert measured_drop >= predicted_drop - 0.10
    assert adapted_at_v == pytest.approx(predicted, rel=0.1)       # the map's power, C_N scaled
    assert math.isfinite(predicted) and predicted_drop > 0.5       # the paper gait is far off here
    assert adapted_at_v < at_held_speed(before_power, before_speed)  # adapting pays
