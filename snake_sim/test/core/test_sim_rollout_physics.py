"""Whole rollouts: conservation, direction of travel, symmetry, scaling, integrator accuracy."""
import dataclasses
import functools

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams, serpenoid
from snake_sim.core import chain
from snake_sim.core.friction import FrictionModel
from snake_sim.core.integrators import ServoStepWorkspace, servo_acceleration, servo_step
from snake_sim.core.kinematic import relative_headings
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

    # The fixed-step servo integrator drifts at second order in dt.
    drifts = []
    for dt in (1e-3, 5e-4):
        z, zd, zd_prev = z0, zd0, zd0
        for _ in range(int(round(0.5 / dt))):
            z, zd_new, _ = servo_step(model, FRICTIONLESS, NO_TORQUE, z, zd, zero, zero, dt, q_start=zero,
                                      dq_start=zero, zd_prev=zd_prev)
            zd_prev, zd = zd, zd_new
        linear_1, angular_1, energy_1 = momenta(model, z, zd)
        drifts.append(np.array([np.abs(linear_1 - linear[0]).max(), abs(angular_1 - angular[0]),
                                abs(energy_1 - energy[0])]))
    assert np.all(drifts[0] < 1e-3 * np.array([np.abs(linear[0]).max(), abs(angular[0]), energy[0]]))
    assert np.all(drifts[1] < 0.3 * drifts[0])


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
    """The mirror image of a turning gait: -phi_i(t) is the serpenoid with beta, gamma and
    omega negated (the wave still runs head to tail). It keeps every speed and reverses
    the heading rate; gamma -> -gamma alone is the mirror shifted by half a period, which
    keeps the heading rate and the power but not the chords (they depend on where in the
    sway the period boundaries fall, by ~sway / turning radius)."""
    friction = FrictionModel.from_surface(DESCRIPTION.surface('paper_fig3'))    # fast transients
    left = simulate(MODEL, friction, SerpenoidParams(0.5, 0.8, 0.15, 6.0), duration=4.2).summary
    mirror = simulate(MODEL, friction, SerpenoidParams(0.5, -0.8, -0.15, -6.0), duration=4.2).summary
    shifted = simulate(MODEL, friction, SerpenoidParams(0.5, 0.8, -0.15, 6.0), duration=4.2).summary
    assert left['heading_rate'] > 0.05                  # gamma > 0 curves the body left: CCW turn
    for key in ('speed', 'arc_speed', 'power_in', 'turning_radius'):
        sign = -1.0 if key == 'turning_radius' else 1.0
        assert np.isclose(left[key], sign * mirror[key], rtol=1e-6), key
    assert np.isclose(left['heading_rate'], -mirror['heading_rate'], rtol=1e-6)
    assert np.isclose(left['heading_rate'], -shifted['heading_rate'], rtol=1e-6)
    assert np.isclose(left['power_in'], shifted['power_in'], rtol=1e-6)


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
    """The fixed step is second order: halving dt about quarters a <0.1 % difference (the gait
    reaches the torque-speed envelope)."""
    kwargs = dict(duration=3.2, mode='servo', servo=SERVO)
    fixed = simulate(MODEL, VISCOUS, FAST_GAIT, **kwargs).summary
    half = simulate(MODEL, VISCOUS, FAST_GAIT, dt=5e-4, **kwargs).summary
    adaptive = simulate(MODEL, VISCOUS, FAST_GAIT, integrator='adaptive', **kwargs).summary
    assert adaptive['energy_balance_residual'] < 1e-6
    for key in ('speed', 'power_in', 'power_loss'):
        assert np.isclose(fixed[key], half[key], rtol=1e-3), key
        assert np.isclose(fixed[key], adaptive[key], rtol=1e-3), key
        assert abs(half[key] - adaptive[key]) < 0.4 * abs(fixed[key] - adaptive[key]), key
    assert 0 < adaptive['tracking_error_rms'] < 0.05


def test_coulomb_adaptive_energy_balance():
    coulomb = FrictionModel.from_surface(DESCRIPTION.surface('paper_efficient'), kind='coulomb')
    summary = simulate(MODEL, coulomb, FAST_GAIT, duration=3.2, integrator='adaptive').summary
    assert summary['energy_balance_residual'] < 1e-6
    assert summary['power_loss'] > 0


# The paper gait on its surface, n = 9 and 6, from rest: 2 transient periods, 3 averaged.
PAPER_GAIT = SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=3.0)
PERIOD = 2.0 * np.pi / PAPER_GAIT.omega
SKIP, PERIODS = 2, 3


@functools.cache
def paper_gait_servo(n_links, dt):
    """(net COM speed from positions, from the integral of the COM velocity (m/s), summary, trajectory):
    the whole periods after the transient, COM interpolated linearly at the exact window ends."""
    description = DESCRIPTION.with_overrides(n_links=n_links)
    model, servo = SnakeModel.from_description(description), ServoModel.from_description(description)
    result = simulate(model, VISCOUS, PAPER_GAIT, duration=(SKIP + PERIODS) * PERIOD, dt=dt, mode='servo',
                      servo=servo, record=True, skip_periods=SKIP)
    traj = result.trajectory
    t, start, end = traj['t'], SKIP * PERIOD, (SKIP + PERIODS) * PERIOD

    def at(key, time):
        return np.interp(time, t, traj[key])
    displacement = np.array([at('com_x', end) - at('com_x', start), at('com_y', end) - at('com_y', start)])
    inside = (t > start) & (t < end)
    times = np.r_[start, t[inside], end]
    integral = np.array([np.trapezoid(np.r_[at(key, start), traj[key][inside], at(key, end)], times)
                         for key in ('com_vx', 'com_vy')])
    return displacement, integral, result.summary, traj


@pytest.mark.parametrize('dt', [1e-3, 2e-3])
def test_com_position_is_the_integral_of_the_com_velocity(dt):
    """Positions are the trapezoid integral of the velocities: the net COM displacement over the
    averaged periods equals the integral of the sampled COM velocity (semi-implicit Euler: 2.6 %
    apart at 1 kHz; now ~1e-8)."""
    displacement, integral, _, _ = paper_gait_servo(9, dt)
    assert np.linalg.norm(displacement) / (PERIODS * PERIOD) > 0.07           # m/s: it really crawls
    assert np.linalg.norm(displacement - integral) < 1e-6 * np.linalg.norm(displacement)


@pytest.mark.parametrize('n_links', [9, 6])
@pytest.mark.parametrize('dt', [1e-3, 2e-3])
def test_steady_state_energy_balance(n_links, dt):
    """Whole periods in steady state: mean P_in = mean P_L of the sampled series to 1e-4 (measured
    ~1e-5 at 1 kHz, ~4e-5 at 0.5 kHz; semi-implicit Euler: 2e-3 at 1 kHz). The servo torque is
    sampled at the end state, simultaneous with the joint speed."""
    _, _, summary, traj = paper_gait_servo(n_links, dt)
    t, start, end = traj['t'], SKIP * PERIOD, (SKIP + PERIODS) * PERIOD
    kinetic_change = np.interp(end, t, traj['kinetic_energy']) - np.interp(start, t, traj['kinetic_energy'])
    assert abs(kinetic_change) < 1e-6 * summary['power_in'] * (end - start)   # steady: K_E periodic
    assert abs(summary['power_in'] - summary['power_loss']) <= 1e-4 * summary['power_in']


def test_halving_dt_changes_speed_and_power_little():
    """1 kHz is converged: halving dt changes the net speed and P_in by < 0.1 % (measured 3e-5, 1e-5)."""
    coarse, fine = paper_gait_servo(9, 1e-3), paper_gait_servo(9, 5e-4)
    speeds = [np.linalg.norm(run[0]) for run in (coarse, fine)]
    assert abs(speeds[1] / speeds[0] - 1.0) < 2e-4
    assert abs(fine[2]['power_in'] / coarse[2]['power_in'] - 1.0) < 2e-4


def test_servo_fixed_step_is_second_order():
    """The state after 1 s against a tight LSODA solution: the error quarters when dt halves."""
    nq, n_joints = MODEL.nq, MODEL.n_joints
    q0, dq0, _ = serpenoid(0.0, PAPER_GAIT, n_joints)
    z0 = np.zeros(nq)
    z0[2:] = relative_headings(q0) - relative_headings(q0).mean()

    def rhs(t, y):
        q, dq, _ = serpenoid(t, PAPER_GAIT, n_joints)
        return np.concatenate([y[nq:], servo_acceleration(MODEL, VISCOUS, SERVO, y[:nq], y[nq:], q, dq)[0]])
    exact = solve_ivp(rhs, (0.0, 1.0), np.r_[z0, np.zeros(nq)], method='LSODA', rtol=1e-11, atol=1e-13)
    assert exact.success
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        workspace = ServoStepWorkspace(MODEL, VISCOUS, SERVO, dt)
        z, zd, zd_prev, q_start, dq_start = z0, np.zeros(nq), np.zeros(nq), q0, dq0
        for k in range(1, int(round(1.0 / dt)) + 1):
            q, dq, _ = serpenoid(k * dt, PAPER_GAIT, n_joints)
            z, zd_new, _ = workspace.step(z, zd, q, dq, q_start, dq_start, zd_prev)
            zd_prev, zd, q_start, dq_start = zd, zd_new, q, dq
        errors.append(np.abs(np.r_[z, zd] - exact.y[:, -1]).max())
    assert errors[1] < 2e-4                                   # rad, rad/s at 1 kHz
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.1)


def test_a_joint_thrown_into_its_stop_bounces_back_as_the_continuous_model_does():
    """An unpowered 3-link snake on frictionless ground, joint_1 turning at 8 rad/s towards
    its 90 degree stop (ServoModel.stop_torque: a contact spring-damper past it). Against a
    tight LSODA solution of the continuous model: the joint enters the stop by a few mrad,
    comes back, and the stop's damper takes the same energy; the fixed step converges to it.
    Without the stop the joint swings 0.08 rad past."""
    model = SnakeModel(3, 0.1, 0.4, 4.1667e-4)
    unpowered = dataclasses.replace(NO_TORQUE, stop_angle=SERVO.stop_angle,
                                    stop_stiffness=SERVO.stop_stiffness, stop_damping=SERVO.stop_damping)
    z0 = absolute_from_generalized(np.array([0.0, 0.0, 0.0, 1.3, -0.2]))
    zd0 = absolute_from_generalized(np.array([0.0, 0.0, 0.0, 8.0, 0.0]))
    nq, zero, duration = model.nq, np.zeros(model.n_joints), 0.2

    def rhs(t, y):
        return np.concatenate([y[nq:], servo_acceleration(model, FRICTIONLESS, unpowered, y[:nq], y[nq:],
                                                          zero, zero)[0]])
    exact = solve_ivp(rhs, (0.0, duration), np.r_[z0, zd0], method='LSODA', rtol=1e-10, atol=1e-12,
                      max_step=1e-4, dense_output=True)
    assert exact.success
    y = exact.sol(np.linspace(0.0, duration, 2001))
    exact_past = np.diff(y[2:nq], axis=0)[0].max() - SERVO.stop_angle
    kinetic = momenta(model, y[:nq].T, y[nq:].T)[2]
    exact_loss = kinetic[0] - kinetic[-1]

    def fixed_step(servo, dt):
        workspace = ServoStepWorkspace(model, FRICTIONLESS, servo, dt)
        z, zd, zd_prev, joint_1 = z0, zd0, zd0, []
        for _ in range(int(round(duration / dt))):
            z_new, zd_new, _ = workspace.step(z, zd, zero, zero, zero, zero, zd_prev)
            zd_prev, z, zd = zd, z_new, zd_new
            joint_1.append(z[3] - z[2])
        return np.array(joint_1), z, zd
    free_swing, _, _ = fixed_step(NO_TORQUE, 1e-3)
    assert free_swing.max() - SERVO.stop_angle > 0.05                             # measured 0.082
    errors = []
    for dt in (1e-3, 5e-4):
        joint_1, z, zd = fixed_step(unpowered, dt)
        assert 0.0 < joint_1.max() - SERVO.stop_angle < 2.0 * exact_past < 5e-3   # measured 3.5, 2.0 mrad
        assert joint_1[-1] < SERVO.stop_angle                                     # it came back
        loss = kinetic[0] - momenta(model, z, zd)[2]
        assert loss == pytest.approx(exact_loss, rel=0.1)                         # measured 4 %, 1 %
        errors.append(np.abs(np.r_[z, zd] - y[:, -1]).max())
        print(f'stop at dt {1e3 * dt:g} ms: {1e3 * (joint_1.max() - SERVO.stop_angle):.2f} mrad in '
              f'(LSODA {1e3 * exact_past:.2f}), damper loss {100 * (loss / exact_loss - 1):+.1f} % of '
              f'LSODA\'s')
    print(f'error ratio per halving of dt: {errors[0] / errors[1]:.2f}')
    assert errors[1] < errors[0] / 3.0                                            # measured 4.1
