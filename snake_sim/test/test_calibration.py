"""The shipped calibrations re-simulated: /cmd_vel steering constants and gait map entries.

Each constant in snake.yaml's ``gait`` section and each gait map entry came from the
simulator; here a few of them are simulated again with the dynamics core as the
sim stack runs it (servo mode, the description's robot), so a change to the model
or to the figures' definitions that moves them fails here instead of silently
mis-steering the robot.
"""
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_gait.core.gait_map import GaitMap
from snake_sim.core import FrictionModel, ServoModel, SnakeModel
from snake_sim.core.rollout import simulate

DESCRIPTION = load_description()
PAPER_SHAPE = {'alpha': 0.7, 'beta': 0.8}


def servo_rollout(gait: SerpenoidParams, surface, periods: int):
    model = SnakeModel.from_description(DESCRIPTION)
    return simulate(model, FrictionModel.from_surface(surface), gait, mode='servo',
                    servo=ServoModel.from_description(DESCRIPTION),
                    duration=(2 + periods) * gait.period).summary


@pytest.mark.slow
@pytest.mark.parametrize('omega', [1.5, 3.0])
def test_speed_per_omega(omega):
    summary = servo_rollout(SerpenoidParams(gamma=0.0, omega=omega, **PAPER_SHAPE),
                            DESCRIPTION.surface(), periods=3)
    assert summary['speed'] == pytest.approx(DESCRIPTION.gait.speed_per_omega * omega, rel=1e-2)


@pytest.mark.slow
@pytest.mark.parametrize('omega', [1.5, 3.0])
def test_yaw_rate_per_gamma(omega):
    gamma = 0.1
    summary = servo_rollout(SerpenoidParams(gamma=gamma, omega=omega, **PAPER_SHAPE),
                            DESCRIPTION.surface(), periods=4)
    expected = DESCRIPTION.gait.yaw_rate_per_gamma * omega * gamma
    assert summary['heading_rate'] == pytest.approx(expected, rel=2e-2)


GAIT_MAP = GaitMap.load()
# (entry index, calibration point index): the ends and the middle of the map.
MAP_POINTS = [(0, 1), (len(GAIT_MAP.entries) // 2, 2), (len(GAIT_MAP.entries) - 1, 3)]


@pytest.mark.slow
@pytest.mark.parametrize('entry_index, point', MAP_POINTS)
def test_gait_map_entries_reproduce(entry_index, point):
    """The map's speed (1 %) and power (2 %) at one of its calibration omegas."""
    entry = GAIT_MAP.entries[entry_index]
    base = DESCRIPTION.surface()
    surface = type(base)(f'ratio {entry.ratio}', entry.ratio * base.c_n, base.c_n, base.mu_t, base.mu_n)
    gait = SerpenoidParams(alpha=entry.alpha, beta=entry.beta, gamma=0.0, omega=entry.omega[point])
    summary = servo_rollout(gait, surface, periods=1)
    assert summary['speed'] == pytest.approx(entry.speed[point], rel=1e-2)
    assert entry.power_in, 'the shipped map carries power_in (study gait-map writes it)'
    assert summary['power_in'] == pytest.approx(entry.power_in[point], rel=2e-2)
