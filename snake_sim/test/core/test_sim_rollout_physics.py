"""Whole rollouts: conservation, direction of travel, symmetry, scaling, integrator accuracy."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_sim.core import chain
from snake_sim.core.friction import FrictionModel
from snake_sim.core.integrators import servo_acceleration, servo_step
from snake_sim.core.model import SnakeModel, absolute_from_generalized
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
MODEL = SnakeModel.from_description(DESCRIPTION)
SERVO = ServoModel.from_description(DESCRIPTION)
VISCOUS = FrictionModel.from_surface(DESCRIPTION.surface('paper_efficient'))
FAST_GAIT = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=6.0)     # period 1.05 s
FRICTIONLESS = FrictionModel(c_t=0.0, c_n=0.0)
NO_TORQUE = ServoModel(kp=0.0, kd=0.0, torque_limit=1.0, velocity_limit=1.0)


def momenta(model, z, zd):
    """World linear momentum (kg m/s) and angular momentum about the origin (kg m^2/s)."""
    cos, sin = np.cos(z[..., 2:]), np.sin(z[..., 2:])
    vel = chain.link_velocities(model, zd, cos, sin)
    rx, ry = chain.link_cm_positions(model, z, cos, sin)
    m = model.link_mass
    linear = m * np.stack([vel.vx.sum(-1), vel.vy.sum(-1)], -1)
    angular = np.sum(m * (rx * vel.vy - ry * vel.vx) + model.link_inertia * vel.omega, axis=-1)
    return linear, angular, chain.kinetic_energy(model, vel)


def random_start(model, seed):
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-0.8, 0.8, model.nq), rng.normal(size=model.nv)
    return absolute_from_generalized(q), absolute_from_generalized(v)


def test_frictionless_torque_free_motion_conserves_energy_and_momenta():
    model = SnakeModel(5, 0.1, 0.4, 4.1667e-4)
    z0, zd0 = random_start(model, 0)
    zero = np.zeros(model.n_joints)
    nq = model.nq

    def rhs(t, y):
        return np.concatenate([y[nq:], servo_acceleration(model, FRICTIONLESS, NO_TORQUE, y[:nq], y[nq:],
                                                          zero, zero)[0]])
    sol = solve_ivp(rhs, (0.0, 2.0), np.concatenate([z0, zd0]), method='DOP853', rtol=1e-11, atol=1e-12)
    assert sol.success
    linear, angular, energy = momenta(model, sol.y[:nq].T, sol.y[nq:].T)
    np.testing.assert_allclose(linear - linear[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(angular - angular[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(energy / energy[0], 1.0, rtol=1e-8)
    assert np.ptp(sol.y[2]) > 0.1                       # it really moved

    # The fixed-step servo integrator (semi-implicit Euler) drifts at first order in dt.
    drifts = []
    for dt in (1e-3, 5e-4):
        z, zd = z0, zd0
        for _ in range(int(round(0.5 / dt))):
            z, zd = servo_step(model, FRICTIONLESS, NO_TORQUE, z, zd, zero, zero, dt)[:2]
        linear_1, angular_1, energy_1 = momenta(model, z, zd)
        drifts.append(np.array([np.abs(linear_1 - linear[0]).max(), abs(angular_1 - angular[0]),
                                abs(energy_1 - energy[0])]))
    assert np.all(drifts[0] < 0.05 * np.array([np.abs(linear[0]).max(), abs(angular[0]), energy[0]]))
    assert np.all(drifts[1] < 0.6 * drifts[0])


def test_kinematic_shape_changes_without_friction_keep_momentum():
    """Joints driven, no ground: the body's momentum and angular momentum stay at their start values."""
    result = simulate(MODEL, FRICTIONLESS, FAST_GAIT, duration=3.2, record=True)
    traj = result.trajectory
    z = absolute_from_generalized(np.column_stack([traj['base_x'], traj['base_y'], traj['base_heading'],
                                                   traj['joint_positions']]))
    zd = absolute_from_generalized(np.column_stack([traj['base_velocity'], traj['joint_velocities']]))
    linear, angular, _ = momenta(MODEL, z, zd)
    np.testing.assert_allclose(linear - linear[0], 0.0, atol=1e-7)        # RK4 error only
    np.testing.assert_allclose(angular - angular[0], 0.0, atol=1e-7)
    assert abs(result.summary['power_loss']) < 1e-12


@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
def test_snake_moves_towards_its_head(kind):
    """beta, omega > 0: the wave runs head -> tail and the snake moves towards its head; omega < 0 reverses.

    The abrupt start turns the body (by ~0.9 rad here), so the direction is checked against
    the body's own mean heading after the transient, not against world x.
    """
    friction = FrictionModel.from_surface(DESCRIPTION.surface('paper_efficient'), kind=kind)
    for omega, sign in ((3.0, 1.0), (-3.0, -1.0)):
        result = simulate(MODEL, friction, SerpenoidParams(0.7, 0.8, 0.0, omega), duration=6.3, record=True)
        traj, summary = result.trajectory, result.summary
        window = traj['t'] >= summary['window_start']
        displacement = np.array([traj['com_x'][-1] - traj['com_x'][window][0],
                                 traj['com_y'][-1] - traj['com_y'][window][0]])
        heading = traj['heading'][window].mean()
        along = displacement @ np.array([np.cos(heading), np.sin(heading)])
        assert sign * along > 0.95 * np.linalg.norm(displacement) > 0.1
        assert sign * summary['speed'] > 0.05


def test_isotropic_friction_gives_no_net_motion():
    isotropic = FrictionModel.from_surface(DESCRIPTION.surface('isotropic'))
    # Force -C m V on every element: the total is -C P, so any momentum decays as exp(-C t);
    # four periods (4.2 s, C = 5/s) leave the start transient at ~1e-9.
    summary = simulate(MODEL, isotropic, FAST_GAIT, duration=5.3, skip_periods=4).summary
    assert abs(summary['speed']) < 1e-6
    assert abs(summary['heading_rate']) < 1e-6
    assert summary['power_loss'] > 0.1                  # the body does work on the ground


def test_gamma_sign_mirrors_the_turn():
    """Averaged figures: gamma -> -gamma keeps the speed and reverses the heading rate."""
    friction = FrictionModel.from_surface(DESCRIPTION.surface('paper_fig3'))    # fast transients
    left = simulate(MODEL, friction, SerpenoidParams(0.5, 0.8, 0.15, 6.0), duration=4.2).summary
    right = simulate(MODEL, friction, SerpenoidParams(0.5, 0.8, -0.15, 6.0), duration=4.2).summary
    assert left['heading_rate'] > 0.05                  # gamma > 0 curves the body left: CCW turn
    assert np.isclose(left['heading_rate'], -right['heading_rate'], rtol=1e-6)
    assert np.isclose(left['speed'], right['speed'], rtol=1e-6)
    assert np.isclose(left['power_in'], right['power_in'], rtol=1e-6)


def test_speed_is_proportional_to_omega_when_inertia_is_small():
    """Friction time constants << period: quasi-static crawling, V_cm ~ omega (the paper's Fig. 4 claim)."""
    friction = FrictionModel(c_t=20.0, c_n=200.0)
    ratios = [simulate(MODEL, friction, SerpenoidParams(0.5, 0.8, 0.0, omega), duration=3.05 * 6.2832 / omega)
              .summary['speed'] / omega for omega in (0.5, 1.0, 2.0)]
    assert ratios[0] > 0
    np.testing.assert_allclose(ratios, ratios[0], rtol=0.02)


def test_kinematic_fixed_step_agrees_with_adaptive_and_converges():
    fixed = simulate(MODEL, VISCOUS, FAST_GAIT, duration=3.2).summary
    adaptive = simulate(MODEL, VISCOUS, FAST_GAIT, duration=3.2, integrator='adaptive').summary
    half = simulate(MODEL, VISCOUS, FAST_GAIT, duration=3.2, dt=5e-4).summary
    assert adaptive['energy_balance_residual'] < 1e-6
    assert fixed['energy_balance_residual'] < 1e-6
    for key in ('speed', 'power_in', 'power_loss', 'kinetic_energy'):
        assert np.isclose(fixed[key], adaptive[key], rtol=1e-6), key
        assert np.isclose(fixed[key], half[key], rtol=1e-8), key     # RK4 at 1 kHz is converged


@pytest.mark.slow
def test_servo_fixed_step_agrees_with_adaptive_and_converges():
    """Semi-implicit Euler is first order: halving dt about halves a <0.1 % difference."""
    kwargs = dict(duration=3.2, mode='servo', servo=SERVO)
    fixed = simulate(MODEL, VISCOUS, FAST_GAIT, **kwargs).summary
    half = simulate(MODEL, VISCOUS, FAST_GAIT, dt=5e-4, **kwargs).summary
    adaptive = simulate(MODEL, VISCOUS, FAST_GAIT, integrator='adaptive', **kwargs).summary
    assert adaptive['energy_balance_residual'] < 1e-6
    for key in ('speed', 'power_in', 'power_loss'):
        assert np.isclose(fixed[key], half[key], rtol=2e-3), key
        assert np.isclose(fixed[key], adaptive[key], rtol=2e-3), key
        assert abs(half[key] - adaptive[key]) < 0.7 * abs(fixed[key] - adaptive[key]), key
    assert 0 < adaptive['tracking_error_rms'] < 0.05


def test_coulomb_adaptive_energy_balance():
    coulomb = FrictionModel.from_surface(DESCRIPTION.surface('paper_efficient'), kind='coulomb')
    summary = simulate(MODEL, coulomb, FAST_GAIT, duration=3.2, integrator='adaptive').summary
    assert summary['energy_balance_residual'] < 1e-6
    assert summary['power_loss'] > 0
