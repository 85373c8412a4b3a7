"""Fixed-step integrator of the servo mode (real-time sim node, batched studies).

``servo_step``: one step of the chain in absolute coordinates (see :mod:`.model`).
Semi-implicit (symplectic) Euler: the new velocity from the dynamics at the old
state, the new position from the new velocity; first order in dt. The servo
torques are implicit (linear in the new joint speeds, solved together with the
dynamics): the PD gains against a light link (~4e-4 kg*m^2) and the slope of the
torque-speed envelope are stiff (eigenvalues down to ~ -5e3 1/s), so an explicit
step at 1 kHz would be unstable or chatter. Friction and Coriolis terms are explicit
(their rates, ~C_N and ~mu*g/v_reg, are far below 1/dt).

``servo_step`` works on any batch shape and is the reference; :class:`ServoStepWorkspace`
takes the same step for one state with preallocated arrays and ~20 NumPy calls
instead of ~120 (the single rollout and the sim node run it; tested equal to 1e-10).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from . import chain

# The PD law is taken without the active-set pass when every joint keeps this margin
# (relative to the torque limit) inside its torque-speed envelope: far above rounding.
_ENVELOPE_MARGIN = 1e-9


def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    if rhs.ndim == 1:
        return np.linalg.solve(matrix, rhs)
    return np.linalg.solve(matrix, rhs[..., None])[..., 0]


def _terms(model, friction, servo, z, zd):
    """(M_z with the rotor inertia, friction minus bias force, friction power) at (z, zd)."""
    cos, sin = np.cos(z[..., 2:]), np.sin(z[..., 2:])
    vel = chain.link_velocities(model, zd, cos, sin)
    mass = chain.mass_matrix(model, cos, sin)
    force, friction_power = chain.friction_force(model, friction, vel, cos, sin)
    force -= chain.bias_force(model, cos, sin, zd[..., 2:])
    if servo.rotor_inertia:
        mass[..., 2:, 2:] += servo.rotor_inertia * (model.joint_map @ model.joint_map.T)
    return mass, force, friction_power


def _servo_piece(pd_torque, upper, lower):
    """+1 where the servo saturates at its upper bound, -1 at the lower, 0 where the PD law holds."""
    return (pd_torque > upper) * 1 - (pd_torque < lower)


def _active_set_solve(servo, pd_a, pd_b, dphi, solve):
    """The implicit servo torques and the new velocities: ``(zd_new, tau)``.

    Every joint torque is made affine in the new joint speed, tau = a + b * dphi_new:
    the PD law ``pd_a + pd_b * dphi_new`` (with q_new = q + dt * dphi_new), or the
    envelope bound it is clamped to (its slope is a damping of ~tau_limit/velocity_limit,
    as stiff as kd). Which one applies is found by an active-set pass: start from the
    explicit torque, re-solve while the new speeds put a joint on another piece.
    ``solve(a, b) -> (zd_new, dphi_new)`` solves the step's linear system.
    """
    u0, u1, l0, l1 = servo.bound_lines(dphi)
    piece = _servo_piece(pd_a + pd_b * dphi, u0 + u1 * dphi, l0 + l1 * dphi)
    for _ in range(3):
        at_upper, at_lower = piece > 0, piece < 0
        a = np.where(at_upper, u0, np.where(at_lower, l0, pd_a))
        b = np.where(at_upper, u1, np.where(at_lower, l1, pd_b))
        zd_new, dphi_new = solve(a, b)
        tau = a + b * dphi_new
        new_piece = _servo_piece(pd_a + pd_b * dphi_new, u0 + u1 * dphi_new, l0 + l1 * dphi_new)
        if np.array_equal(new_piece, piece):
            break
        piece = new_piece
    return zd_new, tau


def _new_velocities(solve, mass, momentum, joint_map, dt, a, b):
    """Solve the step with servo torques tau = a + b * dphi_new: ``(zd_new, dphi_new)``.

    ``(M_z - dt J diag(b) J^T) zd_new = M_z zd + dt (Q - bias) + dt J a`` (``momentum`` is
    the first two terms of the right-hand side), J = ``joint_map``.
    """
    matrix = mass.copy()
    matrix[..., 2:, 2:] -= dt * (joint_map * b[..., None, :]) @ joint_map.T
    rhs = momentum.copy()
    rhs[..., 2:] += dt * (a @ joint_map.T)
    zd_new = solve(matrix, rhs)
    return zd_new, zd_new[..., 3:] - zd_new[..., 2:-1]


def servo_step(model, friction, servo, z, zd, q_ref, dq_ref, dt):
    """Advance ``(z, zd)`` by ``dt`` (s) with the servo tracking ``(q_ref, dq_ref)``.

    Shapes: z, zd (..., n+2); q_ref, dq_ref (..., n-1) in rad, rad/s (the reference
    at the end of the step). Returns ``(z_new, zd_new, tau)``: tau (N*m, (..., n-1))
    is the servo torque applied during the step.
    """
    theta, omega = z[..., 2:], zd[..., 2:]
    mass, force, _ = _terms(model, friction, servo, z, zd)
    phi, dphi = theta[..., 1:] - theta[..., :-1], omega[..., 1:] - omega[..., :-1]
    joint_map = model.joint_map
    momentum = np.einsum('...ij,...j->...i', mass, zd) + dt * force

    def solve(a, b):
        return _new_velocities(_solve, mass, momentum, joint_map, dt, a, b)

    pd_a, pd_b = servo.kp * (q_ref - phi) + servo.kd * dq_ref, -(servo.kd + dt * servo.kp)
    zd_new, tau = _active_set_solve(servo, pd_a, pd_b, dphi, solve)
    return z + dt * zd_new, zd_new, tau


class ServoStepWorkspace:
    """:func:`servo_step` for one state (z, zd of shape (n+2,)), with preallocated work arrays.

    The same equations, arranged for ~20 NumPy calls instead of ~120 (each costs
    ~0.5-1 us, which dominates at n = 9). Planar vectors of the links are complex
    numbers ``x + iy``, ``e_k = exp(i theta_k)``. ``B zd = sqrt(m) V`` with the links'
    world CM velocities ``V_i = dx + i dy + sum_k lever_ik i omega_k e_k``.
    Then ``M_z = B^T B + I_cm`` (theta block), and the right-hand side
    ``M_z zd + dt (Q - bias)`` is ``B^T P`` plus the rotation rows, with per link
    ``P = sqrt(m) (V + dt F/m + dt sum_k lever_ik omega_k^2 e_k)`` (the last term is the
    bias force); both come from one product ``[B^T; P^T] [B^T; P^T]^T``. Viscous friction
    in world axes is ``F = m (a V + b e^2 conj(V))`` (``a = -(C_T + C_N)/2``,
    ``b = -(C_T - C_N)/2``, the corrected Eq. 11); other kinds go through
    :meth:`FrictionModel.link_forces`. Everything linear in ``s = [z, zd, q_ref, dq_ref, 1]``
    is one constant matrix product: the exponents of ``e_k`` and ``dt b e_k^2``, the
    rotation rows (rotation momentum, viscous friction torque, PD impulse), the PD torque
    and the envelope test. While every joint keeps a margin inside its envelope (before
    and after the step) the PD law holds and its stiffness is a constant matrix;
    otherwise the reference active-set pass runs. The system matrix is symmetric
    positive definite: Cholesky (LAPACK ``dposv``).
    """

    def __init__(self, model, friction, servo, dt: float):
        self.model, self.friction, self.servo, self.dt = model, friction, servo, float(dt)
        n, nz, nj = model.n_links, model.nq, model.n_joints
        self._n_joints = nj
        self._root_m = root_m = float(np.sqrt(model.link_mass))
        # [B^T; P^T] (n+3, 2n) real; its complex view has one column per link.
        self._products = np.zeros((nz + 1, 2 * n))
        products_c = self._products.view(complex)
        products_c[0], products_c[1] = root_m, 1j * root_m
        self._velocity_map, self._velocity_map_theta = self._products[:nz], products_c[2:nz]
        self._spin = 1j * root_m * model.lever.T                       # row k of B^T over e_k
        self._centripetal = self.dt * root_m * model.lever
        self._viscous = friction.is_linear
        keep, self._mirror = 1.0, 0.0               # V + dt F/m = keep V + mirror e^2 conj(V)
        if self._viscous:
            keep = 1.0 - self.dt * (friction.c_t + friction.c_n) / 2.0
            self._mirror = -self.dt * (friction.c_t - friction.c_n) / 2.0
        self._impulse_weights = np.array([keep, 1.0, 1.0])           # P = weights @ [V; friction; bias]
        self._pd_b = -(servo.kd + self.dt * servo.kp)
        joint_stiffness = model.joint_map @ model.joint_map.T
        self._mass_rest = np.zeros((nz, nz))                           # M_z - B^T B
        self._mass_rest[2:, 2:] = np.eye(n) * model.link_inertia + servo.rotor_inertia * joint_stiffness
        self._pd_matrix_rest = self._mass_rest.copy()                  # ... - dt J diag(pd_b) J^T
        self._pd_matrix_rest[2:, 2:] -= self.dt * self._pd_b * joint_stiffness
        self._torque_impulse = np.zeros((nz, nj))                      # dt [0; 0; J]
        self._torque_impulse[2:] = self.dt * model.joint_map
        self._linear, self._post = self._linear_maps()
        self._torque_room = servo.torque_limit * (1.0 - _ENVELOPE_MARGIN)
        # Work arrays, and views into them that stay valid.
        self._state = np.empty(self._linear.shape[1])
        self._state[-1] = 1.0
        rows = self._linear.shape[0]
        self._linear_out = np.empty(rows + 2 * nj)                     # then the post-step torques
        self._linear_rows, self._post_rows = self._linear_out[:rows], self._linear_out[rows:]
        exponents = 2 if self._mirror else 1
        self._exponent = self._linear_out[:2 * n * exponents].view(complex)
        self._exp = np.empty(n * exponents, dtype=complex)
        self._e, self._mirror_e2 = self._exp[:n], self._exp[n:]
        self._e_column, self._e_xy = self._e.reshape(n, 1), self._e.view(float).reshape(n, 2)
        start = 2 * n * exponents
        self._rotation = self._linear_out[start:start + nz]
        self._pd_pair = self._linear_out[start + nz:start + nz + 2 * nj]
        self._checks = self._linear_out[start + nz + 2 * nj:]          # explicit test, post-step torques
        self._parts = np.zeros((3, 2 * n))                             # [V; dt F/m; dt bias] * sqrt(m)
        parts_c = self._parts.view(complex)
        self._velocity_c, self._friction_c = parts_c[0], parts_c[1]
        self._bias_xy = self._parts[2].reshape(n, 2)
        self._gram = np.empty((nz + 1, nz + 1))
        self._mass, self._momentum = self._gram[:nz, :nz], self._gram[:nz, nz]

    def _linear_maps(self):
        """(rows of the linear part in s = [z, zd, q_ref, dq_ref, 1], post-step torque rows in zd_new)."""
        model, servo, dt = self.model, self.servo, self.dt
        n, nz, nj = model.n_links, model.nq, model.n_joints
        joint_map, width = model.joint_map, 2 * nz + 2 * nj + 1
        theta, zd_cols = slice(2, nz), slice(nz + 2, 2 * nz)
        e_exponent = np.zeros((n, 2, width))                           # [0, theta_k]
        e_exponent[:, 1, theta] = np.eye(n)
        exponents = [e_exponent.reshape(2 * n, width)]
        if self._mirror:                                               # [log|mirror|, 2 theta_k (+ pi)]
            mirror_exponent = 2.0 * e_exponent
            mirror_exponent[:, 0, -1] = np.log(abs(self._mirror))
            mirror_exponent[:, 1, -1] = 0.0 if self._mirror > 0 else np.pi
            exponents.append(mirror_exponent.reshape(2 * n, width))
        pd = np.zeros((nj, width))                                     # pd_a = kp (q_ref - phi) + kd dq_ref
        pd[:, theta] = -servo.kp * joint_map.T
        pd[:, 2 * nz:2 * nz + nj] = servo.kp * np.eye(nj)
        pd[:, 2 * nz + nj:2 * nz + 2 * nj] = servo.kd * np.eye(nj)
        speed = np.zeros((nj, width))                                  # dphi
        speed[:, zd_cols] = joint_map.T
        spin_momentum = model.link_inertia
        if self._viscous:
            spin_momentum -= dt * model.link_mass * self.friction.c_n * self.friction.torque_factor(
                model.link_length)
        rotation = self._torque_impulse @ pd
        rotation[2:, zd_cols] += spin_momentum * np.eye(n) + servo.rotor_inertia * joint_map @ joint_map.T
        # The envelope test: all of |tau|, |tau + slope dphi|, |slope dphi| below the torque
        # limit (with the margin) puts every joint inside lower(dphi) <= tau <= upper(dphi),
        # for the explicit torque and (rows of ``post``) the torque after the step.
        slope = servo.torque_limit / servo.velocity_limit
        explicit = pd + self._pd_b * speed
        linear = np.concatenate(exponents + [rotation, pd, pd, explicit, explicit + slope * speed,
                                             slope * speed])
        post = np.concatenate([self._pd_b * speed[:, nz:2 * nz], (self._pd_b + slope) * speed[:, nz:2 * nz]])
        return linear, post

    def step(self, z: np.ndarray, zd: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray):
        """:func:`servo_step` for one state; returns new arrays ``(z_new, zd_new, tau)``."""
        dt, omega, products = self.dt, zd[2:], self._products
        np.concatenate((z, zd, q_ref, dq_ref, _ONE), out=self._state)
        np.matmul(self._linear, self._state, out=self._linear_rows)
        np.exp(self._exponent, out=self._exp)
        np.multiply(self._spin, self._e_column, out=self._velocity_map_theta)
        np.matmul(zd, self._velocity_map, out=self._parts[0])          # sqrt(m) V, interleaved x, y
        np.matmul(self._centripetal, (omega * omega)[:, None] * self._e_xy, out=self._bias_xy)
        friction_torque = None
        if not self._viscous:
            friction_torque = self._coulomb_impulse(omega)
        elif self._mirror:
            np.multiply(self._mirror_e2, np.conj(self._velocity_c), out=self._friction_c)
        np.matmul(self._impulse_weights, self._parts, out=products[-1])
        np.matmul(products, products.T, out=self._gram)
        # Both arrays are fresh and may be overwritten; the transpose of the symmetric matrix
        # is in Fortran order, which saves LAPACK a copy.
        _, zd_new, info = lapack.dposv((self._mass + self._pd_matrix_rest).T,
                                       self._right_hand_side(friction_torque), overwrite_a=1, overwrite_b=1)
        if info == 0:
            post = np.matmul(self._post, zd_new, out=self._post_rows)
            post += self._pd_pair
            if np.abs(self._checks).max() < self._torque_room:
                return z + dt * zd_new, zd_new, post[:self._n_joints].copy()
        # Some joint is at or near its envelope: the reference active-set pass.
        pd_a = self._pd_pair[:self._n_joints].copy()
        mass = self._mass + self._mass_rest
        momentum = self._right_hand_side(friction_torque) - self._torque_impulse @ pd_a

        def solve(a, b):
            return _new_velocities(_cholesky_solve, mass, momentum, self.model.joint_map, dt, a, b)
        zd_new, tau = _active_set_solve(self.servo, pd_a, self._pd_b, omega[1:] - omega[:-1], solve)
        return z + dt * zd_new, zd_new, tau

    def _right_hand_side(self, friction_torque):
        """A new array: ``M_z zd + dt (Q - bias)`` plus the PD impulse of ``pd_a``."""
        rhs = self._momentum + self._rotation
        if friction_torque is not None:
            rhs[2:] += friction_torque
        return rhs

    def _coulomb_impulse(self, omega):
        """Fill sqrt(m) dt F/m into the impulse parts; return dt tau_cm (N*m*s) of every link."""
        e = self._e
        link_velocity = self._velocity_c * np.conj(e) / self._root_m  # v_t + i v_n, link frames
        f_t, f_n, tau, _ = self.friction.link_forces(self.model, link_velocity.real, link_velocity.imag,
                                                     omega)
        np.multiply((f_t + 1j * f_n) * e, self.dt / self._root_m, out=self._friction_c)
        return self.dt * tau


_ONE = np.ones(1)


def _cholesky_solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve with a symmetric positive definite matrix (one state); LU if Cholesky fails."""
    _, solution, info = lapack.dposv(matrix, rhs)
    return solution if info == 0 else np.linalg.solve(matrix, rhs)


def servo_acceleration(model, friction, servo, z, zd, q_ref, dq_ref):
    """(zdd, tau, friction_power): the continuous servo-mode dynamics (explicit servo law), for scipy."""
    mass, force, friction_power = _terms(model, friction, servo, z, zd)
    tau = servo.torque(np.diff(z[..., 2:], axis=-1), np.diff(zd[..., 2:], axis=-1), q_ref, dq_ref)
    force[..., 2:] += tau @ model.joint_map.T
    return _solve(mass, force), tau, friction_power
