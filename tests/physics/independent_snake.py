"""An independent second formulation of the planar snake, to check ``snake_sim.core`` against.

Written from the physics (docs/dynamics.md, the description YAML and the servo and
friction law definitions), not from the project's model code, and importing none of it.
Where ``snake_sim.core`` uses spatial-vector recursions in tail-tip coordinates, this
module uses a different set of coordinates and a different derivation:

* Generalised coordinates ``q = [X, Y, theta_1 .. theta_n]``: the **centre of mass**
  (X, Y) (m) of the whole body and the **absolute** link headings (rad, CCW, from world
  +x). Links and joints count from the tail; the paper's link i (from 1) is index i - 1.
  Joint j (paper index j from 1, array index j - 1) sits between links j and j + 1 with
  angle ``phi_j = theta_{j+1} - theta_j``; ``phi = D theta``.
* Link i's CM is at ``r_i = R + sum_k A[i, k] e_k`` with ``e_k = (cos, sin)(theta_k)``;
  ``A`` is the tail-tip lever matrix (L below the diagonal, L/2 on it) minus its column
  means, so the COM coordinates separate the translation exactly: the mass matrix is
  ``M = blockdiag(m_tot I_2, J(theta))``.
* Equations of motion from d'Alembert's principle projected on the coordinates (Kane's
  form, equal to Lagrange's equations): with the CM velocity Jacobians ``J_i`` (2 x nq) and
  angular ones ``j_i``, ``M = sum m J_i^T J_i + I j_i^T j_i`` and the velocity-product
  term ``c = sum m J_i^T (dJ_i/dt qd)``, where ``dJ_i/dt qd = -sum_k A[i, k] thetad_k^2 e_k``.
  ``M qdd + c = sum J_i^T F_i + j_i^T T_i + D_theta^T tau``. A unit test checks M and c
  against Lagrange's equations differentiated numerically from the kinetic energy.
* Ground friction per unit mass (Eq. 9) on each link, from its CM velocity split into
  the link's tangential and normal components: viscous ``f_t = -C_T m v_t``,
  ``f_n = -C_N m v_n``, ``T = -C_N m L^2/12 omega`` (the corrected Eq. 13, about the CM),
  or regularised anisotropic Coulomb integrated along the link by Gauss-Legendre
  quadrature of any order.
* Drive modes: ``kinematic`` (joints follow the serpenoid exactly; the three base
  coordinates X, Y, theta_1 are integrated, joint torques follow from the joint rows) and
  ``servo`` (all n + 2 coordinates integrated; PD servo with torque limit and
  torque-speed envelope).
* Integration: ``scipy.integrate.solve_ivp`` at rtol 1e-9 (DOP853 for the kinematic
  base; BDF with an approximate servo Jacobian for the stiff servo mode, whose PD
  against the light links has eigenvalues to ~-5e3 1/s). The input work, the friction
  work and the time integrals of K_E and of the mean heading are extra states, so the
  window averages are differences of integrated states, with no sampling.

Units: SI throughout (m, kg, kg*m^2, s, rad, rad/s, N, N*m, W, J, 1/s).
"""
from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import yaml
from scipy.integrate import solve_ivp

DESCRIPTION_YAML = (pathlib.Path(__file__).resolve().parents[2] / 'snake_description' / 'snake_description'
                    / 'config' / 'snake.yaml')
STANDARD_GRAVITY = 9.80665   # m/s^2, when the description gives none
MIN_SKIP_PERIODS = 2
IMPLICIT_METHODS = ('Radau', 'BDF', 'LSODA')


@dataclasses.dataclass(frozen=True)
class Body:
    """n_links uniform links of length link_length (m), mass link_mass (kg) and inertia
    link_inertia (kg*m^2) about their CM (z axis)."""
    n_links: int
    link_length: float
    link_mass: float
    link_inertia: float

    @property
    def total_mass(self) -> float:
        """kg"""
        return self.n_links * self.link_mass


@dataclasses.dataclass(frozen=True)
class Ground:
    """Viscous coefficients c_t, c_n (1/s, per unit mass) or, with kind 'coulomb', the
    Coulomb coefficients mu_t, mu_n (dimensionless) regularised at v_reg (m/s) and
    integrated with quadrature_points Gauss-Legendre points per link, under the normal
    load g dm (gravity in m/s^2)."""
    c_t: float = 0.0
    c_n: float = 0.0
    kind: str = 'viscous'
    mu_t: float = 0.0
    mu_n: float = 0.0
    v_reg: float = 0.02
    quadrature_points: int = 4
    gravity: float = STANDARD_GRAVITY


@dataclasses.dataclass(frozen=True)
class Servo:
    """PD servo: kp (N*m/rad), kd (N*m*s/rad), continuous torque_limit (N*m), no-load
    speed velocity_limit (rad/s), rotor_inertia (kg*m^2 reflected at the joint)."""
    kp: float
    kd: float
    torque_limit: float
    velocity_limit: float
    rotor_inertia: float = 0.0

    def torque(self, phi, dphi, phi_ref, dphi_ref):
        """N*m: ``clip(kp (phi_ref - phi) + kd (dphi_ref - dphi), lower, upper)``. The envelope
        of a geared DC servo: driving in the direction of motion at most
        ``torque_limit (1 - |dphi|/velocity_limit)`` (zero at the no-load speed, never
        negative), braking (against the motion) with the full torque_limit."""
        pd = self.kp * (phi_ref - phi) + self.kd * (dphi_ref - dphi)
        speed_fraction = dphi / self.velocity_limit
        upper = self.torque_limit * np.clip(1.0 - speed_fraction, 0.0, 1.0)
        lower = -self.torque_limit * np.clip(1.0 + speed_fraction, 0.0, 1.0)
        return np.minimum(np.maximum(pd, lower), upper)


@dataclasses.dataclass(frozen=True)
class Gait:
    """Serpenoid (Eq. 1): ``phi_j(t) = 2 alpha sin(omega t + (j - 1) beta + phase) + gamma`` for
    joints j = 1..n-1 from the tail; alpha, beta, gamma, phase in rad, omega in rad/s.
    ``phase`` (not in the paper) shifts the wave in time, for the mirror identity."""
    alpha: float
    beta: float
    gamma: float
    omega: float
    phase: float = 0.0

    def joints(self, t: float, n_joints: int):
        """(phi, dphi, ddphi) at time t (s): rad, rad/s, rad/s^2, each (n_joints,)."""
        wave = self.omega * t + self.beta * np.arange(n_joints) + self.phase
        sin, cos = np.sin(wave), np.cos(wave)
        amplitude = 2.0 * self.alpha
        return (amplitude * sin + self.gamma, amplitude * self.omega * cos,
                -amplitude * self.omega ** 2 * sin)

    @property
    def period(self) -> float:
        """s"""
        return 2.0 * math.pi / abs(self.omega)


def load_yaml_description(path: pathlib.Path = DESCRIPTION_YAML) -> dict:
    """The description YAML as a dict (read directly: no project code involved)."""
    with open(path, encoding='utf-8') as handle:
        return yaml.safe_load(handle)


def body_from_description(description: dict, n_links=None, link_length=None, link_mass=None) -> Body:
    """The description's links; overriding length or mass makes the inertia that of a
    uniform box of the description's width, m (L^2 + w^2)/12 (what the CLI does)."""
    links = description['links']
    n = links['count'] if n_links is None else n_links
    if link_length is None and link_mass is None:
        return Body(n, links['length'], links['mass'], links['inertia_zz'])
    length = links['length'] if link_length is None else link_length
    mass = links['mass'] if link_mass is None else link_mass
    return Body(n, length, mass, mass * (length ** 2 + links['width'] ** 2) / 12.0)


def ground_from_description(description: dict, surface: str | None = None, kind: str = 'viscous',
                            **overrides) -> Ground:
    """A surface of the description (its default when None); overrides: Ground fields."""
    surfaces = description['surfaces']
    values = surfaces[surface or surfaces['default']]
    gravity = description.get('environment', {}).get('gravity', STANDARD_GRAVITY)
    fields = dict(c_t=values['c_t'], c_n=values['c_n'], mu_t=values['mu_t'], mu_n=values['mu_n'],
                  kind=kind, gravity=gravity)
    return Ground(**(fields | overrides))


def servo_from_description(description: dict) -> Servo:
    gains, joints = description['servo'], description['joints']
    return Servo(kp=gains['kp'], kd=gains['kd'], torque_limit=joints['torque_limit'],
                 velocity_limit=joints['velocity_limit'], rotor_inertia=gains.get('rotor_inertia', 0.0))


class SnakeChain:
    """Equations of motion of the chain in COM + absolute-angle coordinates.

    nq = n + 2: q = [X, Y, theta_1..theta_n] (m, m, rad); qd its rate.
    """

    def __init__(self, body: Body, ground: Ground, servo: Servo | None = None):
        if body.n_links < 2:
            raise ValueError('need at least two links')
        self.body, self.ground, self.servo = body, ground, servo
        n, length = body.n_links, body.link_length
        self.n = n
        self.nq = n + 2
        tail_lever = np.tril(np.full((n, n), length), -1) + np.eye(n) * (length / 2.0)
        self.lever = tail_lever - tail_lever.mean(axis=0)         # r_i - R = sum_k lever[i, k] e_k
        self.tail_lever = tail_lever
        self.difference = np.diff(np.eye(n), axis=0)              # (n-1, n): phi = D theta
        self.rotor = servo.rotor_inertia if servo is not None else 0.0
        self._gram = body.link_mass * self.lever.T @ self.lever
        self._angle_inertia = (body.link_inertia * np.eye(n)
                               + self.rotor * (self.difference.T @ self.difference))
        nodes, weights = np.polynomial.legendre.leggauss(ground.quadrature_points)
        self.quadrature_offsets = nodes * (length / 2.0)          # m from the CM along the link
        self.quadrature_fractions = weights / 2.0                 # fraction of the link's mass

    # -- kinematics ---------------------------------------------------------------------
    def link_cm_positions(self, q):
        """(x, y) of each link's CM, m, two (n,) arrays."""
        theta = q[2:]
        return q[0] + self.lever @ np.cos(theta), q[1] + self.lever @ np.sin(theta)

    def velocity_jacobians(self, q):
        """J_x, J_y (n, nq): the links' CM velocities (m/s) are ``J_x qd``, ``J_y qd``."""
        theta = q[2:]
        jac_x = np.zeros((self.n, self.nq))
        jac_y = np.zeros((self.n, self.nq))
        jac_x[:, 0] = 1.0
        jac_y[:, 1] = 1.0
        jac_x[:, 2:] = -self.lever * np.sin(theta)
        jac_y[:, 2:] = self.lever * np.cos(theta)
        return jac_x, jac_y

    def link_velocities(self, q, qd):
        """(v_x, v_y, omega) of each link's CM: m/s, m/s, rad/s, three (n,) arrays."""
        theta, rate = q[2:], qd[2:]
        return (qd[0] - self.lever @ (rate * np.sin(theta)), qd[1] + self.lever @ (rate * np.cos(theta)),
                rate)

    # -- dynamics -----------------------------------------------------------------------
    def mass_matrix(self, q):
        """M (nq, nq), kg and kg*m^2 blocks; the kinetic energy is ``qd^T M qd / 2``."""
        m, inertia = self.body.link_mass, self.body.link_inertia
        jac_x, jac_y = self.velocity_jacobians(q)
        mass = m * (jac_x.T @ jac_x + jac_y.T @ jac_y)
        mass[2:, 2:] += inertia * np.eye(self.n) + self.rotor * (self.difference.T @ self.difference)
        return mass

    def velocity_product(self, q, qd):
        """c (nq,): ``sum_i m J_i^T (dJ_i/dt qd)``, the centripetal terms (N, N*m)."""
        theta, rate = q[2:], qd[2:]
        squared = rate * rate
        accel_x = -self.lever @ (squared * np.cos(theta))
        accel_y = -self.lever @ (squared * np.sin(theta))
        jac_x, jac_y = self.velocity_jacobians(q)
        return self.body.link_mass * (jac_x.T @ accel_x + jac_y.T @ accel_y)

    def friction(self, q, qd):
        """Ground friction on each link: (F_x, F_y, T) in N, N, N*m (world axes, torque
        about the CM), and the dissipated power P_L (W, >= 0)."""
        theta = q[2:]
        v_x, v_y, rate = self.link_velocities(q, qd)
        return self._link_friction(np.cos(theta), np.sin(theta), v_x, v_y, rate)

    def _link_friction(self, cos, sin, v_x, v_y, rate):
        m, length, ground = self.body.link_mass, self.body.link_length, self.ground
        v_t = cos * v_x + sin * v_y          # along the link, towards the head
        v_n = -sin * v_x + cos * v_y         # across it, to the left
        if ground.kind == 'viscous':
            f_t = -ground.c_t * m * v_t
            f_n = -ground.c_n * m * v_n
            torque = -ground.c_n * m * length ** 2 / 12.0 * rate
        elif ground.kind == 'coulomb':
            # Point s from the CM slides with (v_t, v_n + s omega); load g dm.
            v_n_points = v_n[:, None] + rate[:, None] * self.quadrature_offsets
            speed = np.sqrt(v_t[:, None] ** 2 + v_n_points ** 2 + ground.v_reg ** 2)
            load = ground.gravity * m * self.quadrature_fractions
            df_t = -load * ground.mu_t * v_t[:, None] / speed
            df_n = -load * ground.mu_n * v_n_points / speed
            f_t, f_n = df_t.sum(axis=1), df_n.sum(axis=1)
            torque = df_n @ self.quadrature_offsets
        else:
            raise ValueError(f'unknown friction kind {ground.kind!r}')
        force_x = cos * f_t - sin * f_n
        force_y = sin * f_t + cos * f_n
        power_loss = -np.sum(f_t * v_t + f_n * v_n + torque * rate)
        return force_x, force_y, torque, power_loss

    def generalized_friction(self, q, qd):
        """Q (nq,) of the friction (N, N*m) and P_L (W)."""
        force_x, force_y, torque, power_loss = self.friction(q, qd)
        jac_x, jac_y = self.velocity_jacobians(q)
        generalized = jac_x.T @ force_x + jac_y.T @ force_y
        generalized[2:] += torque
        return generalized, power_loss

    def joint_torques_from_residual(self, residual_theta):
        """tau (n-1,) N*m with ``D^T tau = residual_theta`` (the angle rows of
        ``M qdd + c - Q``): joint j carries everything beyond it, tau_j = sum_{k > j} r_k."""
        beyond = np.cumsum(residual_theta[::-1])[::-1]
        return beyond[1:]

    def kinetic_energy(self, q, qd):
        """J"""
        return 0.5 * qd @ self.mass_matrix(q) @ qd

    # -- the same equations in closed form (what the integrators call) ------------------
    # With the COM coordinates the translation rows are m_tot I_2 and no velocity product
    # (the lever columns sum to zero); the angle block is G_kl cos(theta_k - theta_l) + I,
    # G = m lever^T lever, and the angle rows' velocity product is
    # sum_l G_kl sin(theta_k - theta_l) thetad_l^2. Tested equal to the Jacobian form.
    def angle_terms(self, q, qd):
        """(J (n, n) kg*m^2, c_theta (n,) N*m, Q (nq,) friction N and N*m, P_L W)."""
        theta, rate = q[2:], qd[2:]
        cos, sin = np.cos(theta), np.sin(theta)
        cos_diff = np.outer(cos, cos) + np.outer(sin, sin)
        sin_diff = np.outer(sin, cos) - np.outer(cos, sin)        # sin(theta_k - theta_l)
        gram = self._gram
        inertia_block = gram * cos_diff + self._angle_inertia
        velocity_product = (gram * sin_diff) @ (rate * rate)
        generalized, power_loss = self._friction_closed_form(qd, cos, sin, rate)
        return inertia_block, velocity_product, generalized, power_loss

    def _friction_closed_form(self, qd, cos, sin, rate):
        lever = self.lever
        v_x = qd[0] - lever @ (rate * sin)
        v_y = qd[1] + lever @ (rate * cos)
        force_x, force_y, torque, power_loss = self._link_friction(cos, sin, v_x, v_y, rate)
        generalized = np.empty(self.nq)
        generalized[0], generalized[1] = force_x.sum(), force_y.sum()
        generalized[2:] = -sin * (lever.T @ force_x) + cos * (lever.T @ force_y) + torque
        return generalized, power_loss


@dataclasses.dataclass(frozen=True)
class Figures:
    """Whole-period averages over [window_start, window_end] (s), SI units.

    speed: net COM displacement over the window / its duration, signed (+ when the
    displacement points within 90 deg of the mean body heading, i.e. towards the head), m/s;
    speed_along_heading: the displacement projected on the window's mean heading / duration,
    m/s; heading_rate: mean link heading change / duration, rad/s; power_in: mean
    sum tau_j dphi_j/dt, W; power_loss: mean friction dissipation, W; kinetic_energy:
    mean K_E, J; energy_residual: (W_in - W_L - Delta K_E) over the whole run, J;
    work_in: J over the whole run.
    """
    speed: float
    speed_along_heading: float
    heading_rate: float
    power_in: float
    power_loss: float
    kinetic_energy: float
    energy_residual: float
    work_in: float
    window_start: float
    window_end: float
    final_state: np.ndarray
    function_evaluations: int
    solution: object = dataclasses.field(repr=False, default=None)   # scipy OdeSolution, dense

    @property
    def relative_energy_residual(self) -> float:
        return abs(self.energy_residual) / abs(self.work_in)


# Extra integrated states after the mechanical ones: input work, friction work (J),
# integral of K_E (J*s) and of the mean link heading (rad*s).
_EXTRA = 4


def _kinematic_rates(chain: SnakeChain, gait: Gait, t: float, y: np.ndarray):
    """Base coordinates b = [X, Y, theta_1], y = [b, db/dt, extras]. The angles are
    theta = theta_1 + psi(t), psi the cumulative joint angles; projecting the equations on
    the base directions (X, Y, and all angles together) removes the joint torques,
    since the sum of D^T tau over the links is zero."""
    n = chain.n
    phi, dphi, ddphi = gait.joints(t, n - 1)
    psi = np.concatenate([[0.0], np.cumsum(phi)])
    dpsi = np.concatenate([[0.0], np.cumsum(dphi)])
    ddpsi = np.concatenate([[0.0], np.cumsum(ddphi)])
    q = np.concatenate([y[:2], y[2] + psi])
    qd = np.concatenate([y[3:5], y[5] + dpsi])
    inertia_block, velocity_product, generalized, power_loss = chain.angle_terms(q, qd)
    total_mass = chain.body.total_mass
    heading_accel = ((generalized[2:] - velocity_product - inertia_block @ ddpsi).sum()
                     / inertia_block.sum())
    theta_accel = heading_accel + ddpsi
    residual = inertia_block @ theta_accel + velocity_product - generalized[2:]
    tau = chain.joint_torques_from_residual(residual)
    kinetic = 0.5 * (total_mass * (qd[0] ** 2 + qd[1] ** 2) + qd[2:] @ inertia_block @ qd[2:])
    return np.concatenate([y[3:6], [generalized[0] / total_mass, generalized[1] / total_mass, heading_accel,
                                    tau @ dphi, power_loss, kinetic, np.mean(q[2:])]]), tau


def _servo_rates(chain: SnakeChain, gait: Gait, t: float, y: np.ndarray):
    """y = [q, qd, extras]; all n + 2 coordinates free, the servos act on the joint angles."""
    nq = chain.nq
    q, qd = y[:nq], y[nq:2 * nq]
    phi_ref, dphi_ref, _ = gait.joints(t, chain.n - 1)
    phi, dphi = chain.difference @ q[2:], chain.difference @ qd[2:]
    tau = chain.servo.torque(phi, dphi, phi_ref, dphi_ref)
    inertia_block, velocity_product, generalized, power_loss = chain.angle_terms(q, qd)
    total_mass = chain.body.total_mass
    joint_forces = chain.difference.T @ tau
    theta_accel = np.linalg.solve(inertia_block, generalized[2:] - velocity_product + joint_forces)
    kinetic = 0.5 * (total_mass * (qd[0] ** 2 + qd[1] ** 2) + qd[2:] @ inertia_block @ qd[2:])
    return np.concatenate([qd, [generalized[0] / total_mass, generalized[1] / total_mass], theta_accel,
                           [tau @ dphi, power_loss, kinetic, np.mean(q[2:])]]), tau


def _servo_jacobian(chain: SnakeChain, gait: Gait, t: float, y: np.ndarray):
    """An approximate Jacobian of the servo rates for the implicit solver's Newton
    iterations (it changes how fast they converge, not the solution): only the stiff
    part, the servo torque against the link inertia. A joint inside its envelope has
    d tau/d phi = -kp, d tau/d dphi = -kd; a clipped one follows the envelope's bound
    (slope -torque_limit/velocity_limit while driving, 0 while braking)."""
    nq, servo = chain.nq, chain.servo
    q, qd = y[:nq], y[nq:2 * nq]
    phi_ref, dphi_ref, _ = gait.joints(t, chain.n - 1)
    phi, dphi = chain.difference @ q[2:], chain.difference @ qd[2:]
    pd = servo.kp * (phi_ref - phi) + servo.kd * (dphi_ref - dphi)
    clipped = servo.torque(phi, dphi, phi_ref, dphi_ref) != pd
    bound_slope = np.where((pd > 0) == (dphi > 0), -servo.torque_limit / servo.velocity_limit, 0.0)
    bound_slope = np.where(np.abs(dphi) < servo.velocity_limit, bound_slope, 0.0)
    position_gain = np.where(clipped, 0.0, -servo.kp)
    speed_gain = np.where(clipped, bound_slope, -servo.kd)
    inertia_block = chain.angle_terms(q, qd)[0]
    difference = chain.difference
    size = 2 * nq + _EXTRA
    jacobian = np.zeros((size, size))
    jacobian[:nq, nq:2 * nq] = np.eye(nq)
    angles, rates = slice(2, nq), slice(nq + 2, 2 * nq)
    jacobian[rates, angles] = np.linalg.solve(
        inertia_block, difference.T @ (position_gain[:, None] * difference))
    jacobian[rates, rates] = np.linalg.solve(
        inertia_block, difference.T @ (speed_gain[:, None] * difference))
    return jacobian


def initial_state(chain: SnakeChain, gait: Gait, mode: str) -> np.ndarray:
    """The project's start (docs/dynamics.md, rollout): joints on the serpenoid at t = 0,
    link 1 turned so that the mean link heading is 0, tail tip at the origin and at rest.
    Kinematic: the tail tip and link 1 at rest while the joints already move at
    dphi(0); servo: everything at rest."""
    n = chain.n
    phi, dphi, _ = gait.joints(0.0, n - 1)
    psi = np.concatenate([[0.0], np.cumsum(phi)])
    theta = psi - psi.mean()
    # COM from the tail tip at the origin
    com_x = np.mean(chain.tail_lever @ np.cos(theta))
    com_y = np.mean(chain.tail_lever @ np.sin(theta))
    q = np.concatenate([[com_x, com_y], theta])
    if mode == 'kinematic':
        rate = np.concatenate([[0.0], np.cumsum(dphi)])
        # COM velocity of a body whose tail tip is at rest: mean of the CM velocities.
        com_vx = np.mean(chain.tail_lever @ (-rate * np.sin(theta)))
        com_vy = np.mean(chain.tail_lever @ (rate * np.cos(theta)))
        mechanical = np.array([com_x, com_y, theta[0], com_vx, com_vy, 0.0])
    elif mode == 'servo':
        mechanical = np.concatenate([q, np.zeros(chain.nq)])
    else:
        raise ValueError(f'unknown mode {mode!r}')
    return np.concatenate([mechanical, np.zeros(_EXTRA)])


def full_coordinates(chain: SnakeChain, gait: Gait, mode: str, t: float, y: np.ndarray):
    """(q, qd) (nq,) each, from a state of either mode at time t (s)."""
    if mode == 'servo':
        return y[:chain.nq], y[chain.nq:2 * chain.nq]
    phi, dphi, _ = gait.joints(t, chain.n - 1)
    psi = np.concatenate([[0.0], np.cumsum(phi)])
    dpsi = np.concatenate([[0.0], np.cumsum(dphi)])
    return (np.concatenate([y[:2], y[2] + psi]), np.concatenate([y[3:5], y[5] + dpsi]))


def run(chain: SnakeChain, gait: Gait, mode: str, periods_averaged: int, *,
        skip_periods: int = MIN_SKIP_PERIODS, method: str | None = None, rtol: float = 1e-9,
        atol: float = 1e-11) -> Figures:
    """Integrate skip_periods + periods_averaged whole gait periods from the project's start
    and average over the last periods_averaged of them.

    method: a solve_ivp method (default DOP853 for kinematic, BDF for the stiff servo; an implicit
    method gets the approximate servo Jacobian). atol is absolute on every state (m,
    rad, m/s, rad/s, J); 1e-11 keeps it below rtol times every state's scale here.
    """
    if mode == 'servo' and chain.servo is None:
        raise ValueError("mode 'servo' needs a Servo")
    rates = _kinematic_rates if mode == 'kinematic' else _servo_rates
    window_start = skip_periods * gait.period
    window_end = (skip_periods + periods_averaged) * gait.period
    y0 = initial_state(chain, gait, mode)
    method = method or ('DOP853' if mode == 'kinematic' else 'BDF')
    options = {}
    if mode == 'servo' and method in IMPLICIT_METHODS:
        options['jac'] = lambda t, y: _servo_jacobian(chain, gait, t, y)
    solution = solve_ivp(lambda t, y: rates(chain, gait, t, y)[0], (0.0, window_end), y0,
                         method=method, rtol=rtol, atol=atol, dense_output=True, **options)
    if not solution.success:
        raise RuntimeError(f'integration failed: {solution.message}')
    start, end = solution.sol(window_start), solution.y[:, -1]
    span = window_end - window_start
    q_start, _ = full_coordinates(chain, gait, mode, window_start, start)
    q_end, qd_end = full_coordinates(chain, gait, mode, window_end, end)
    q_first, qd_first = full_coordinates(chain, gait, mode, 0.0, y0)
    work_in_start, work_loss_start, kinetic_start, heading_start = start[-_EXTRA:]
    work_in_end, work_loss_end, kinetic_end, heading_end = end[-_EXTRA:]
    # COM coordinates are states: the displacement is their difference.
    displacement = q_end[:2] - q_start[:2]
    mean_heading = (heading_end - heading_start) / span
    along = float(displacement @ [math.cos(mean_heading), math.sin(mean_heading)])
    delta_kinetic = chain.kinetic_energy(q_end, qd_end) - chain.kinetic_energy(q_first, qd_first)
    return Figures(
        speed=math.copysign(math.hypot(*displacement), along) / span,
        speed_along_heading=along / span,
        heading_rate=(np.mean(q_end[2:]) - np.mean(q_start[2:])) / span,
        power_in=(work_in_end - work_in_start) / span,
        power_loss=(work_loss_end - work_loss_start) / span,
        kinetic_energy=(kinetic_end - kinetic_start) / span,
        energy_residual=work_in_end - work_loss_end - delta_kinetic,
        work_in=work_in_end,
        window_start=window_start, window_end=window_end,
        final_state=end, function_evaluations=solution.nfev, solution=solution.sol)
