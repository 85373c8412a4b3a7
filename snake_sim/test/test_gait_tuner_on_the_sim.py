"""The gait tuner (snake_gait.core.tuner) closing the loop on the simulator.

Each trial is a servo-mode rollout of the asked gait on paper_efficient (2 settling
periods from rest, then one whole period measured: P_in and net speed, as the energy
monitor gives them). The reference is ``study optimize --speed 0.05`` on the same
model (servo mode, 1 ms): alpha 0.2699, beta 0.8615, omega 0.8619 rad/s, P_in
0.025551 W; the tuner is not told it, and starts from the paper's gait (0.7, 0.8) at
the omega that gives 0.05 m/s (1.856 rad/s, P_in 0.3213 W).
"""
import math

import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core.serpenoid import SerpenoidParams
from snake_gait.core.tuner import GaitTuner, TunerBounds
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
MODEL = SnakeModel.from_description(DESCRIPTION)
SERVO = ServoModel.from_description(DESCRIPTION)
TARGET_SPEED = 0.05                 # m/s
OPTIMUM_POWER = 0.025551            # W, study optimize --speed 0.05 (see the module doc)
START = SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=1.856)
TRIALS = 40
BOUNDS = TunerBounds(alpha=(0.05, 0.75), beta=(0.3, 1.6),
                     position_limit=DESCRIPTION.limits.position,
                     velocity_limit=DESCRIPTION.limits.velocity)


def measure(gait: SerpenoidParams, surface: str = 'paper_efficient'):
    """(P_in W, speed m/s) of one settled period of ``gait``."""
    ground = DESCRIPTION.surface(surface)
    run = simulate(MODEL, FrictionModel(c_t=ground.c_t, c_n=ground.c_n), gait,
                   duration=3 * 2 * math.pi / gait.omega, dt=1e-3, mode='servo', servo=SERVO)
    return run.summary['power_in'], run.summary['speed']


def tune(noise: float = 0.0, seed: int = 0, surface: str = 'paper_efficient',
         trials: int = TRIALS) -> GaitTuner:
    tuner = GaitTuner(TARGET_SPEED, START, BOUNDS)
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        gait = tuner.ask()
        # Every gait tried is inside the trust region and the joint limits.
        assert BOUNDS.alpha[0] - 1e-12 <= gait.alpha <= BOUNDS.alpha[1] + 1e-12
        assert BOUNDS.beta[0] <= gait.beta <= BOUNDS.beta[1]
        assert 2 * gait.alpha + abs(gait.gamma) <= BOUNDS.position_limit + 1e-12
        assert 2 * gait.alpha * gait.omega <= BOUNDS.velocity_limit + 1e-12
        power, speed = measure(gait, surface)
        tuner.tell(power * (1.0 + noise * rng.standard_normal()), speed)
    return tuner


@pytest.mark.slow
def test_the_tuner_finds_the_least_power_gait_at_the_commanded_speed():
    tuner = tune()
    best = tuner.best.gait
    power, speed = measure(best)            # the tuned gait, run again
    print(f'tuned after {TRIALS} trials: alpha {best.alpha:.4f} beta {best.beta:.4f} omega '
          f'{best.omega:.4f} -> P_in {power:.5f} W ({power / OPTIMUM_POWER - 1:+.2%} of the '
          f'optimum), speed {speed:.4f} m/s')
    assert speed == pytest.approx(TARGET_SPEED, rel=0.03)
    assert power == pytest.approx(OPTIMUM_POWER, rel=0.05)
    assert power < 0.1 * measure(START)[0]      # the paper's gait needs 12.6x as much


@pytest.mark.slow
def test_five_percent_noise_on_the_measured_power():
    tuner = tune(noise=0.05, seed=3)
    power, speed = measure(tuner.best.gait)
    print(f'with 5 % noise: P_in {power:.5f} W ({power / OPTIMUM_POWER - 1:+.2%}), '
          f'speed {speed:.4f} m/s')
    assert speed == pytest.approx(TARGET_SPEED, rel=0.03)
    assert power == pytest.approx(OPTIMUM_POWER, rel=0.10)


# study optimize --speed 0.05 --ct 0.2 --cn 20 --mode servo (low_ratio, C_T/C_N 0.01):
# alpha 0.1086, beta 0.7252, omega 0.5098 rad/s, P_in 0.0032320 W (the paper's shape
# at that speed needs 0.2720 W).
LOW_RATIO_OPTIMUM_POWER = 0.0032320


@pytest.mark.slow
@pytest.mark.timeout(900)       # 40 trials of 3 periods up to 12 s each: ~3 min on a busy core
def test_on_a_second_surface_it_finds_that_surfaces_optimum_untold():
    """The same start (the paper's gait at paper_efficient's omega for 0.05 m/s) and
    the same tuner on low_ratio ground: nothing tells it the ground changed."""
    tuner = tune(surface='low_ratio')
    best = tuner.best.gait
    power, speed = measure(best, 'low_ratio')
    print(f'low_ratio, {TRIALS} trials: alpha {best.alpha:.4f} beta {best.beta:.4f} '
          f'omega {best.omega:.4f} -> P_in {power:.6f} W '
          f'({power / LOW_RATIO_OPTIMUM_POWER - 1:+.2%} of that optimum), speed {speed:.4f} m/s')
    assert speed == pytest.approx(TARGET_SPEED, rel=0.03)
    assert power == pytest.approx(LOW_RATIO_OPTIMUM_POWER, rel=0.05)


def test_bad_targets_and_start_are_refused():
    with pytest.raises(ValueError, match='target_speed must be > 0'):
        GaitTuner(0.0, START)
    with pytest.raises(ValueError, match='must move'):
        GaitTuner(0.05, SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=0.0))
    tuner = GaitTuner(0.05, START)
    with pytest.raises(ValueError, match='nothing measured yet'):
        _ = tuner.best
    assert tuner.ask() == tuner.ask()       # the same gait until told
    tuner.tell(math.nan, 0.0)               # a trial that did not move
    assert math.isinf(tuner.history[-1].cost)
