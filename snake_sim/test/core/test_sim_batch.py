"""rollout_batch: B gaits advanced together give the same figures as one by one."""
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import rollout_batch, simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
SURFACE = DESCRIPTION.surface()
PARAMS = np.array([[0.5, 0.8, 0.0, 6.0], [0.3, 1.0, 0.1, 7.0], [0.6, 0.6, -0.05, 8.0]])
KEYS = ('speed', 'heading_rate', 'power_in', 'power_loss', 'kinetic_energy', 'loss_ratio',
        'cost_of_transport',
        'tow_efficiency', 'tracking_error_rms', 'energy_balance_residual', 'periods_averaged')


@pytest.mark.parametrize('mode, friction', [('kinematic', 'viscous'), ('kinematic', 'coulomb'),
                                            ('servo', 'viscous')])
def test_batch_matches_single_rollouts(mode, friction):
    duration = 3.2
    batch = rollout_batch(DESCRIPTION, PARAMS, SURFACE, duration, 1e-3, mode=mode, friction=friction)
    model = SnakeModel.from_description(DESCRIPTION)
    friction_model = FrictionModel.from_surface(SURFACE, kind=friction)
    for i, row in enumerate(PARAMS):
        single = simulate(model, friction_model, SerpenoidParams(*row), duration=duration, mode=mode,
                          servo=ServoModel.from_description(DESCRIPTION), sample_every=10).summary
        for key in KEYS:
            assert batch[key].shape == (len(PARAMS),), key
            assert np.isclose(batch[key][i], single[key], rtol=1e-9, atol=1e-12), (key, i)
    assert batch['wall_time'] > 0


def test_batch_rejects_bad_parameters():
    with pytest.raises(ValueError, match='shape'):
        rollout_batch(DESCRIPTION, np.zeros((2, 3)), SURFACE, 3.0)
    with pytest.raises(ValueError, match='too short'):
        rollout_batch(DESCRIPTION, PARAMS, SURFACE, 1.0)
    with pytest.raises(ValueError, match='mode'):
        rollout_batch(DESCRIPTION, PARAMS, SURFACE, 3.2, mode='teleport')


def test_sampling_every_tenth_step_changes_the_averages_very_little():
    model = SnakeModel.from_description(DESCRIPTION)
    friction = FrictionModel.from_surface(SURFACE)
    full = simulate(model, friction, SerpenoidParams(*PARAMS[1]), duration=3.2).summary
    tenth = simulate(model, friction, SerpenoidParams(*PARAMS[1]), duration=3.2, sample_every=10).summary
    for key in ('speed', 'heading_rate', 'power_in', 'power_loss', 'kinetic_energy'):
        assert np.isclose(full[key], tenth[key], rtol=1e-6), key
    assert tenth['energy_balance_residual'] < 1e-5          # Simpson on 10 ms samples
