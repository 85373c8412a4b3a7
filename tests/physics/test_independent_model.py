"""The project's simulator against an independent second formulation (issue 11, item 6).

``independent_snake`` (this folder) models the same physics in other coordinates (COM and
absolute link angles) and another derivation (Kane / Lagrange, not spatial recursions),
integrated by scipy at rtol 1e-9 without sampling. Both models start from the same state;
their whole-period figures (speed, P_in, P_L, K_E, averaged over the same whole periods
after 2 transient ones) must agree within 0.5 %.

Speed here is the net COM displacement over the window divided by its duration, signed
(+ towards the head); the project's figure is computed from its recorded COM trajectory,
and ``simulate --json``'s ``speed`` key is checked against the same definition.
Kinematic cases run the project's default fixed step (RK4, 1 kHz); servo cases its
adaptive integrator, and the fixed servo step separately on the paper gait.

Cost (CPU time, one core, measured on the shared machine): the fast subset ~18 s, the
whole file ~46 s; the envelope servo case is the dearest (independent ~6 s, the project's
adaptive path ~9 s). Wall time was 3-4x that under a load average of 10-16.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
from pathlib import Path

import independent_snake as ind
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel

FIGURE_TOLERANCE = 0.005       # relative, the 0.5 %
FIGURES = ('speed', 'power_in', 'power_loss', 'kinetic_energy')
SIMULATE = (Path(__file__).resolve().parents[2] / 'ros2_ws' / 'install' / 'snake_sim' / 'lib' / 'snake_sim'
            / 'simulate')


@dataclasses.dataclass(frozen=True)
class Case:
    """One comparison: body (n, L m, m kg; None = description), ground (viscous c_t, c_n in
    1/s, or Coulomb mu_t, mu_n), gait (rad, rad/s), drive mode and the number of averaged
    periods after 2 skipped ones."""
    name: str
    mode: str
    alpha: float
    beta: float
    gamma: float
    omega: float
    c_t: float
    c_n: float
    n_links: int | None = None
    link_length: float | None = None
    link_mass: float | None = None
    periods: int = 2
    friction: str = 'viscous'
    mu_t: float = 0.0
    mu_n: float = 0.0

    @property
    def duration(self) -> float:
        """s: the skipped and the averaged periods exactly."""
        return (ind.MIN_SKIP_PERIODS + self.periods) * 2.0 * math.pi / abs(self.omega)

    def cli_args(self) -> list[str]:
        args = ['--alpha', repr(self.alpha), '--beta', repr(self.beta), '--gamma', repr(self.gamma),
                '--omega', repr(self.omega), '--ct', repr(self.c_t), '--cn', repr(self.c_n),
                '--friction', self.friction, '--mode', self.mode, '--duration', repr(self.duration)]
        if self.friction == 'coulomb':
            args += ['--mu-t', repr(self.mu_t), '--mu-n', repr(self.mu_n)]
        for option, value in (('--links', self.n_links), ('--link-length', self.link_length),
                              ('--link-mass', self.link_mass)):
            if value is not None:
                args += [option, repr(value)]
        return args


PAPER_KINEMATIC = Case('paper gait, n 9, kinematic', 'kinematic', 0.7, 0.8, 0.0, 3.0, 1.0, 10.0, periods=3)
SHORT_KINEMATIC = Case('n 5, L 0.15, m 0.3, kinematic', 'kinematic', 0.5, 1.2, 0.0, 4.0, 2.0, 30.0,
                       n_links=5, link_length=0.15, link_mass=0.3)
TURNING_KINEMATIC = Case('turning, n 7, kinematic', 'kinematic', 0.6, 0.9, 0.15, 2.5, 0.5, 8.0,
                         n_links=7, link_length=0.08, link_mass=0.5)
PAPER_SERVO = Case('paper gait, n 9, servo', 'servo', 0.7, 0.8, 0.0, 3.0, 1.0, 10.0, periods=1)
TURNING_SERVO = Case('turning, n 7, servo', 'servo', 0.6, 0.9, 0.15, 2.5, 0.5, 8.0,
                     n_links=7, link_length=0.08, link_mass=0.5, periods=1)
# Peak reference joint speed 2 alpha omega = 6.5 rad/s, beyond the 6 rad/s no-load speed:
# the torque-speed envelope limits the servos every period.
ENVELOPE_SERVO = Case('n 4, envelope active, servo', 'servo', 0.5, 1.0, -0.1, 6.5, 1.5, 15.0,
                      n_links=4, link_length=0.12, link_mass=0.25, periods=1)
# The project integrates the Coulomb law with 4 Gauss-Legendre points per link, and so does
# the independent model here (its own quadrature of the same law).
COULOMB_KINEMATIC = Case('Coulomb 0.1/1.0, n 9, kinematic', 'kinematic', 0.7, 0.8, 0.0, 3.0, 1.0, 10.0,
                         periods=1, friction='coulomb', mu_t=0.1, mu_n=1.0)
CASES = (PAPER_KINEMATIC, SHORT_KINEMATIC, TURNING_KINEMATIC, COULOMB_KINEMATIC, PAPER_SERVO, TURNING_SERVO,
         ENVELOPE_SERVO)


# -- the two models on one case -------------------------------------------------------------
def independent_chain(case: Case, **ground_overrides) -> ind.SnakeChain:
    description = ind.load_yaml_description()
    body = ind.body_from_description(description, case.n_links, case.link_length, case.link_mass)
    ground = ind.ground_from_description(description, kind=case.friction, c_t=case.c_t, c_n=case.c_n,
                                         mu_t=case.mu_t, mu_n=case.mu_n, **ground_overrides)
    return ind.SnakeChain(body, ground, ind.servo_from_description(description))


def independent_figures(case: Case, **ground_overrides) -> ind.Figures:
    return ind.run(independent_chain(case, **ground_overrides), ind.Gait(case.alpha, case.beta, case.gamma,
                                                                         case.omega),
                   case.mode, case.periods)


def project_rollout(case: Case, integrator: str):
    """The project's simulate() as the CLI builds it, with the trajectory recorded."""
    description = load_description().with_overrides(n_links=case.n_links, length=case.link_length,
                                                      mass=case.link_mass)
    friction = FrictionModel(c_t=case.c_t, c_n=case.c_n, mu_t=case.mu_t, mu_n=case.mu_n, kind=case.friction)
    return simulate(SnakeModel.from_description(description), friction,
                    SerpenoidParams(alpha=case.alpha, beta=case.beta, gamma=case.gamma, omega=case.omega),
                    duration=case.duration, mode=case.mode, servo=ServoModel.from_description(description),
                    integrator=integrator, record=True)


def net_speed(trajectory: dict, start: float, end: float) -> float:
    """m/s: |COM displacement| over [start, end] s / (end - start), + when it points
    within 90 deg of the window's mean body heading (samples interpolated linearly)."""
    t = trajectory['t']
    displacement = np.array([np.interp(end, t, trajectory[key]) - np.interp(start, t, trajectory[key])
                             for key in ('com_x', 'com_y')])
    inside = (t >= start) & (t <= end)
    heading = np.trapezoid(trajectory['heading'][inside], t[inside]) / (t[inside][-1] - t[inside][0])
    along = displacement @ [math.cos(heading), math.sin(heading)]
    return math.copysign(float(np.hypot(*displacement)), along) / (end - start)


def project_figures(case: Case, integrator: str) -> dict:
    result = project_rollout(case, integrator)
    summary = result.summary
    figures = {key: summary[key] for key in ('power_in', 'power_loss', 'kinetic_energy', 'heading_rate',
                                             'window_start', 'window_end')}
    figures['speed'] = net_speed(result.trajectory, summary['window_start'], summary['window_end'])
    figures['json_speed'] = summary['speed']
    return figures


def relative_differences(project: dict, independent: ind.Figures) -> dict:
    return {key: project[key] / getattr(independent, key) - 1.0 for key in FIGURES}


def run_cli(case: Case, *extra: str) -> dict:
    if not os.access(SIMULATE, os.X_OK):
        pytest.fail(f'{SIMULATE} is missing: run `make build`')
    done = subprocess.run([str(SIMULATE), *case.cli_args(), *extra, '--json'], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope='module')
def independent_results() -> dict:
    """Computed once per case and shared (the servo runs take seconds each)."""
    return {}


def independent_for(results: dict, case: Case) -> ind.Figures:
    if case.name not in results:
        results[case.name] = independent_figures(case)
    return results[case.name]


# -- the comparison -----------------------------------------------------------------------------
@pytest.mark.parametrize('case', [PAPER_KINEMATIC, SHORT_KINEMATIC, TURNING_KINEMATIC,
                                  pytest.param(COULOMB_KINEMATIC, marks=pytest.mark.slow)],
                         ids=lambda c: c.name)
def test_kinematic_figures_agree_with_the_independent_model(case, independent_results):
    # The project's kinematic fixed step (RK4, 1 kHz) is its default path.
    project = project_figures(case, 'fixed')
    independent = independent_for(independent_results, case)
    assert project['window_start'] == pytest.approx(independent.window_start, rel=1e-12)
    assert project['window_end'] == pytest.approx(independent.window_end, rel=1e-9)
    differences = relative_differences(project, independent)
    assert max(abs(d) for d in differences.values()) < FIGURE_TOLERANCE, differences


@pytest.mark.slow
@pytest.mark.parametrize('case', [PAPER_SERVO, TURNING_SERVO, ENVELOPE_SERVO], ids=lambda c: c.name)
def test_servo_figures_agree_with_the_independent_model(case, independent_results):
    # The adaptive path: the servo's fixed step is first order (see the report of item 6).
    project = project_figures(case, 'adaptive')
    independent = independent_for(independent_results, case)
    differences = relative_differences(project, independent)
    assert max(abs(d) for d in differences.values()) < FIGURE_TOLERANCE, differences


def test_turning_gait_turns_the_same_way_in_both_models(independent_results):
    project = project_figures(TURNING_KINEMATIC, 'fixed')
    independent = independent_for(independent_results, TURNING_KINEMATIC)
    # gamma > 0 bends every joint left: the snake turns CCW; both rates agree within 0.5 %.
    assert independent.heading_rate > 0.05
    assert project['heading_rate'] == pytest.approx(independent.heading_rate, rel=FIGURE_TOLERANCE)


def test_simulate_json_speed_is_the_net_displacement_speed(independent_results):
    # The CLI's `speed` key is defined as the net COM displacement over the window's whole
    # periods divided by their duration (signed, + towards the head).
    for case in (PAPER_KINEMATIC, TURNING_KINEMATIC):
        figures = run_cli(case)
        independent = independent_for(independent_results, case)
        assert figures['speed'] == pytest.approx(independent.speed, rel=FIGURE_TOLERANCE), case.name


@pytest.mark.slow
def test_servo_fixed_step_figures_agree_with_the_independent_model(independent_results):
    # The 1 kHz fixed step that the sim node and the default CLI use. Its position update
    # was first order (net speed +2.7 % on the paper gait, see the item-6 report); this
    # is the acceptance check of its fix.
    project = project_figures(PAPER_SERVO, 'fixed')
    independent = independent_for(independent_results, PAPER_SERVO)
    differences = relative_differences(project, independent)
    assert max(abs(d) for d in differences.values()) < FIGURE_TOLERANCE, differences


# -- invariants of the independent model itself ---------------------------------------------------
def random_states(chain: ind.SnakeChain, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.concatenate([rng.normal(0.0, 0.3, 2), rng.uniform(-math.pi, math.pi, chain.n)])
        qd = np.concatenate([rng.normal(0.0, 0.2, 2), rng.normal(0.0, 2.0, chain.n)])
        yield q, qd


def lagrange_terms(chain: ind.SnakeChain, q, qd):
    """M and c from the kinetic energy alone, by Lagrange's equations: the link velocities by
    complex-step differentiation of the link positions, M by polarisation of the quadratic
    T(qd), dM/dq by central differences; c = (dM/dt) qd - dT/dq."""
    body = chain.body

    def link_rates(q, qd):
        x, y = chain.link_cm_positions(q + 1e-30j * qd)
        return x.imag / 1e-30, y.imag / 1e-30, qd[2:]

    def kinetic(q, qd):
        v_x, v_y, rate = link_rates(q, qd)
        return 0.5 * (body.link_mass * np.sum(v_x ** 2 + v_y ** 2) + body.link_inertia * np.sum(rate ** 2))

    def mass(q):
        unit = np.eye(chain.nq)
        diag = [kinetic(q, unit[i]) for i in range(chain.nq)]
        return np.array([[kinetic(q, unit[i] + unit[j]) - diag[i] - diag[j] if i != j else 2.0 * diag[i]
                          for j in range(chain.nq)] for i in range(chain.nq)])

    step = 1e-5                 # rad or m: truncation ~1e-10, rounding ~1e-11 relative
    unit = np.eye(chain.nq)
    mass_derivatives = [(mass(q + step * unit[k]) - mass(q - step * unit[k])) / (2 * step)
                        for k in range(chain.nq)]
    mass_rate = sum(qd[k] * mass_derivatives[k] for k in range(chain.nq))
    energy_gradient = np.array([0.5 * qd @ derivative @ qd for derivative in mass_derivatives])
    return mass(q), mass_rate @ qd - energy_gradient


def test_equations_of_motion_are_lagranges_equations():
    chain = ind.SnakeChain(ind.Body(5, 0.12, 0.3, 5e-4), ind.Ground(c_t=1.0, c_n=10.0))
    for q, qd in random_states(chain, 3, seed=1):
        mass, velocity_product = lagrange_terms(chain, q, qd)
        scale = np.abs(mass).max()
        np.testing.assert_allclose(chain.mass_matrix(q), mass, atol=1e-12 * scale)
        np.testing.assert_allclose(chain.velocity_product(q, qd), velocity_product,
                                   atol=1e-6 * np.abs(velocity_product).max())
        assert np.abs(velocity_product).max() > 1e-3      # the check has something to compare


@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
def test_closed_form_terms_equal_the_jacobian_form(kind):
    ground = ind.Ground(c_t=1.0, c_n=10.0, mu_t=0.1, mu_n=1.0, kind=kind)
    servo = ind.Servo(kp=20.0, kd=0.5, torque_limit=4.0, velocity_limit=6.0, rotor_inertia=1e-5)
    chain = ind.SnakeChain(ind.Body(7, 0.1, 0.4, 4e-4), ground, servo)
    for q, qd in random_states(chain, 5, seed=2):
        inertia_block, velocity_product, generalized, power_loss = chain.angle_terms(q, qd)
        mass = chain.mass_matrix(q)
        np.testing.assert_allclose(mass[2:, 2:], inertia_block, atol=1e-14)
        # COM coordinates: translation separates exactly from the rotations
        np.testing.assert_allclose(mass[:2, :2], chain.body.total_mass * np.eye(2), atol=1e-14)
        np.testing.assert_allclose(mass[:2, 2:], 0.0, atol=1e-14)
        np.testing.assert_allclose(chain.velocity_product(q, qd)[2:], velocity_product, atol=1e-13)
        np.testing.assert_allclose(chain.velocity_product(q, qd)[:2], 0.0, atol=1e-13)
        jacobian_generalized, jacobian_power = chain.generalized_friction(q, qd)
        np.testing.assert_allclose(generalized, jacobian_generalized, atol=1e-13)
        # the friction's power through the generalised forces is the links' power
        assert -generalized @ qd == pytest.approx(power_loss, rel=1e-12)
        assert power_loss == pytest.approx(jacobian_power, rel=1e-12)


@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
def test_friction_never_injects_energy(kind):
    chain = ind.SnakeChain(ind.Body(6, 0.1, 0.4, 4e-4),
                           ind.Ground(c_t=0.5, c_n=20.0, mu_t=0.05, mu_n=1.5, kind=kind))
    losses = [chain.friction(q, qd)[3] for q, qd in random_states(chain, 200, seed=3)]
    assert min(losses) > 0.0


def test_viscous_link_force_is_the_integral_of_the_distributed_law():
    # Eq. 9 per unit mass over a uniform link, s in [-L/2, L/2] from the CM: the normal
    # force and the torque about the CM (the corrected Eq. 13, m L^2/12, not L^2/3).
    length, mass, c_t, c_n = 0.15, 0.3, 2.0, 30.0
    chain = ind.SnakeChain(ind.Body(2, length, mass, 1e-3), ind.Ground(c_t=c_t, c_n=c_n))
    q = np.array([0.0, 0.0, 0.4, 0.4])            # both links along 0.4 rad: a rigid rod
    qd = np.array([0.03, -0.05, 1.7, 1.7])
    force_x, force_y, torque, _ = chain.friction(q, qd)
    s = np.linspace(-length / 2, length / 2, 20001)
    dm = mass / length
    v_x, v_y, rate = chain.link_velocities(q, qd)
    direction = np.array([math.cos(0.4), math.sin(0.4)])
    normal = np.array([-direction[1], direction[0]])
    for link in range(2):
        velocity = np.array([v_x[link], v_y[link]])
        v_t, v_n = velocity @ direction, velocity @ normal + s * rate[link]
        f_t = -c_t * v_t * mass
        f_n = np.trapezoid(-c_n * v_n * dm, s)
        tau = np.trapezoid(-c_n * v_n * dm * s, s)
        assert force_x[link] == pytest.approx(f_t * direction[0] + f_n * normal[0], rel=1e-9)
        assert force_y[link] == pytest.approx(f_t * direction[1] + f_n * normal[1], rel=1e-9)
        assert torque[link] == pytest.approx(tau, rel=1e-7)


@pytest.mark.parametrize('case', [PAPER_KINEMATIC, COULOMB_KINEMATIC,
                                  pytest.param(ENVELOPE_SERVO, marks=pytest.mark.slow)], ids=lambda c: c.name)
def test_energy_balance_closes(case, independent_results):
    figures = independent_for(independent_results, case)
    # integral(P_in) = integral(P_L) + Delta K_E over the run, to the integration tolerance
    assert figures.work_in > 1.0
    assert figures.relative_energy_residual < 1e-7


@pytest.mark.parametrize('mode', ['kinematic', 'servo'])
def test_isotropic_friction_gives_no_net_motion(mode):
    # With C_T = C_N = C the friction sums to -C m_tot V_com, so the COM velocity decays as
    # exp(-C t) from its start, whatever the gait: nothing is left after 2 periods at C = 5/s.
    # The kinematic start moves the COM (tail tip at rest, joints moving), the servo start
    # does not; the window's net speed is at most |V_com(0)| exp(-C t_start)/(C span).
    # (servo: a small amplitude keeps the joints inside the torque-speed envelope, whose
    # kinks make the implicit integration slow; the kinematic case keeps the paper's.)
    alpha = 0.3 if mode == 'servo' else PAPER_KINEMATIC.alpha
    case = dataclasses.replace(PAPER_KINEMATIC, mode=mode, alpha=alpha, omega=4.0, c_t=5.0, c_n=5.0,
                               periods=1)
    chain = independent_chain(case)
    start_velocity = 0.0
    if mode == 'kinematic':
        start = ind.initial_state(chain, ind.Gait(case.alpha, case.beta, case.gamma, case.omega), mode)
        start_velocity = math.hypot(*start[3:5])
    figures = independent_figures(case)
    span = figures.window_end - figures.window_start
    bound = start_velocity * math.exp(-case.c_t * figures.window_start) / (case.c_t * span) + 1e-9
    assert abs(figures.speed) < bound < 1e-7      # m/s; the anisotropic paper gait makes 0.08
    assert figures.power_in > 0.5                 # the gait runs: only the net motion is missing
    if mode == 'kinematic':
        assert abs(project_figures(case, 'fixed')['speed']) < bound


@pytest.mark.parametrize('mode', ['kinematic', 'servo'])
def test_opposite_gamma_mirrors_the_motion(mode):
    # phi(t; alpha, -gamma, phase + pi) = -phi(t; alpha, gamma, phase): the start and the
    # whole run are the mirror images (y -> -y, angles -> -angles).
    turning = dataclasses.replace(TURNING_KINEMATIC, periods=1)
    # (servo: a small amplitude keeps the joints inside the torque-speed envelope; fast to integrate)
    case = dataclasses.replace(turning, mode='servo', alpha=0.3, omega=3.0) if mode == 'servo' else turning
    chain = independent_chain(case)
    left = ind.run(chain, ind.Gait(case.alpha, case.beta, case.gamma, case.omega), mode, 1)
    right = ind.run(chain, ind.Gait(case.alpha, case.beta, -case.gamma, case.omega, phase=math.pi), mode, 1)
    mirror = np.ones_like(left.final_state)
    nq = chain.nq if mode == 'servo' else 3
    mirror[1:nq] = -1.0                      # Y and the angles
    mirror[nq + 1:2 * nq] = -1.0             # their rates
    mirror[-1] = -1.0                        # the integral of the mean heading
    np.testing.assert_allclose(right.final_state, mirror * left.final_state, rtol=1e-6, atol=1e-8)
    assert abs(left.heading_rate) > 0.05
    assert right.heading_rate == pytest.approx(-left.heading_rate, rel=1e-6)
    for key in FIGURES:
        assert getattr(right, key) == pytest.approx(getattr(left, key), rel=1e-6), key
