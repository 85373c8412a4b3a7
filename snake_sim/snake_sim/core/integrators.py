"""Fixed-step integrator of the servo mode (real-time sim node, batched studies).

``servo_step``: one step of the chain in absolute coordinates (see :mod:`.model`),
second order in dt. Störmer–Verlet with an implicit-midpoint velocity update (a
Crank–Nicolson / Adams–Bashforth split of the forces):

    z_half = z_k + dt/2 zd_k
    M(z_half) (zd_{k+1} - zd_k) = dt [Q_mid - bias(z_half, w) + J tau_mid]
    z_{k+1} = z_half + dt/2 zd_{k+1}          (= z_k + dt/2 (zd_k + zd_{k+1}))

Every position-dependent term is taken at z_half. Terms linear in the velocity
are taken at the mean velocity ``(zd_k + zd_{k+1})/2``, implicitly: the viscous
friction (a symmetric negative definite operator per link) and the PD servo,
``tau_mid = kp (q_mid - phi_mid) + kd (dq_mid - dphi_mid)`` with
``phi_mid = phi_k + dt/4 (dphi_k + dphi_{k+1})`` and ``(q_mid, dq_mid)`` the mean of the
reference at the step's start and end (so the PD law is the trapezoid of its values at
both ends), clamped to the torque-speed envelope at ``dphi_mid`` (an active-set pass
picks the envelope piece, each piece affine in dphi_{k+1}). So the system matrix stays
symmetric positive definite. The mean of the end references, not the reference at
t_{k+1/2}: the stiff PD pins the *mean* of the end joint speeds to ``dq_mid``, so with
the mid-time reference the sampled joint speeds would be off by dt^2/8 d^3 phi/dt^3 (the
implicit midpoint's stiff defect), which biases the sampled input power through the
large kd dq dphi term (|P_in - P_L|/P_in 2.3e-4 instead of 4e-5 at 2 ms). The quadratic
centripetal (bias) term and Coulomb friction are explicit, at the extrapolated mid-step
velocity ``w = 1.5 zd_k - 0.5 zd_{k-1}`` (AB2; the caller passes ``zd_prev`` =
zd_{k-1}). Positions are the trapezoid integral of the velocities, so the COM position
and the integral of the COM velocity agree to O(dt^2).

Stiffness: the PD gains against a light link (~4e-4 kg*m^2) and the slope of the
envelope have eigenvalues down to ~ -5e3 1/s. The implicit midpoint is A-stable but not
L-stable: such a mode is multiplied by (1 + lambda dt/2)/(1 - lambda dt/2) per step,
-0.43 at 1 kHz, -> -1 for lambda dt >> 1 (below ~200 Hz transients of the joint speeds
ring at the step rate instead of being damped). The explicit terms are far from their
limits: the centripetal rate ~omega, Coulomb ~mu g/v_reg (keep mu g/v_reg dt < ~0.5,
AB2's real-axis limit is 1).

The returned torque is the servo law at the end state (t_{k+1}): sampled torque and
joint speed are simultaneous, so ``tau . dphi`` is the input power at the sample.

``servo_step`` works on any batch shape and is the reference; :class:`ServoStepWorkspace`
takes the same step for one state with preallocated arrays and ~25 NumPy calls
instead of ~130 (the single rollout and the sim node run it; tested equal to 1e-10).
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


def _matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    return np.einsum('...ij,...j->...i', matrix, vector)


def _terms(model, friction, servo, z, zd):
    """(M_z with the rotor inertia, friction minus bias force, friction power) at (z, zd)."""
    cos, sin = np.cos(z[..., 2:]), np.sin(z[..., 2:])
    vel = chain.link_velocities(model, zd, cos, sin)
    mass = _mass(model, servo, cos, sin)
    force, friction_power = chain.friction_force(model, friction, vel, cos, sin)
    force -= chain.bias_force(model, cos, sin, zd[..., 2:])
    return mass, force, friction_power


def _mass(model, servo, cos, sin):
    """M_z(theta) plus the rotor inertia reflected at the joints."""
    mass = chain.mass_matrix(model, cos, sin)
    if servo.rotor_inertia:
        mass[..., 2:, 2:] += servo.rotor_inertia * (model.joint_map @ model.joint_map.T)
    return mass


def viscous_damping(model, friction, cos, sin):
    """K (..., n+2, n+2), symmetric positive semi-definite: viscous friction is ``Q = -K zd``.

    Per link, with the Jacobian J_i of its CM velocity and its axes t_i, n_i:
    ``K = sum_i m J_i^T (C_T t_i t_i^T + C_N n_i n_i^T) J_i`` plus the friction torque
    ``C_N m factor`` on the link's own rate. Viscous friction only.
    """
    n, nz = model.n_links, model.nq
    batch = cos.shape[:-1]
    # (J_i^T t_i)_k and (J_i^T n_i)_k, shape (..., n_links i, nz k).
    along = np.zeros(batch + (n, nz))
    across = np.zeros(batch + (n, nz))
    along[..., 0], along[..., 1] = cos, sin
    across[..., 0], across[..., 1] = -sin, cos
    ci, si = cos[..., :, None], sin[..., :, None]
    ck, sk = cos[..., None, :], sin[..., None, :]
    along[..., 2:] = model.lever * (si * ck - ci * sk)            # lever_ik sin(theta_i - theta_k)
    across[..., 2:] = model.lever * (ci * ck + si * sk)           # lever_ik cos(theta_i - theta_k)
    m = model.link_mass
    out = m * (friction.c_t * np.swapaxes(along, -1, -2) @ along
               + friction.c_n * np.swapaxes(across, -1, -2) @ across)
    spin = m * friction.c_n * friction.torque_factor(model.link_length)
    out[..., 2:, 2:] += spin * np.eye(n)
    return out


def _servo_piece(pd_torque, upper, lower):
    """+1 where the servo saturates at its upper bound, -1 at the lower, 0 where the PD law holds."""
    return (pd_torque > upper) * 1 - (pd_torque < lower)


def _mid_step_bounds(servo, dphi):
    """The envelope at the mid-step speed (dphi + dphi_new)/2 as lines in dphi_new:
    ``upper = u_a + u_b dphi_new``, ``lower = l_a + l_b dphi_new`` (the segments at dphi)."""
    u0, u1, l0, l1 = servo.bound_lines(dphi)
    return u0 + 0.5 * u1 * dphi, 0.5 * u1, l0 + 0.5 * l1 * dphi, 0.5 * l1


def _active_set_solve(pd_a, pd_b, bounds, dphi, solve):
    """The implicit mid-step servo torques and the new velocities: ``(zd_new, tau_mid)``.

    Every joint torque is made affine in the new joint speed, tau = a + b * dphi_new:
    the PD law ``pd_a + pd_b * dphi_new``, or the envelope bound it is clamped to
    (``bounds`` = (u_a, u_b, l_a, l_b), the lines of :func:`_mid_step_bounds`; their
    slope is a damping of ~tau_limit/velocity_limit, as stiff as kd). Which one applies
    is found by an active-set pass: start from the torque at dphi_new = dphi (the old
    speed), re-solve while the new speeds put a joint on another piece.
    ``solve(a, b) -> (zd_new, dphi_new)`` solves the step's linear system.
    """
    u_a, u_b, l_a, l_b = bounds
    piece = _servo_piece(pd_a + pd_b * dphi, u_a + u_b * dphi, l_a + l_b * dphi)
    for _ in range(3):
        at_upper, at_lower = piece > 0, piece < 0
        a = np.where(at_upper, u_a, np.where(at_lower, l_a, pd_a))
        b = np.where(at_upper, u_b, np.where(at_lower, l_b, pd_b))
        zd_new, dphi_new = solve(a, b)
        tau = a + b * dphi_new
        new_piece = _servo_piece(pd_a + pd_b * dphi_new, u_a + u_b * dphi_new, l_a + l_b * dphi_new)
        if np.array_equal(new_piece, piece):
            break
        piece = new_piece
    return zd_new, tau


def _with_stops(solve, servo, phi, dphi, dt):
    """``solve(a, b)`` with the joint stops' mid-step torques (``ServoModel.stop_lines``) added
    to the servo's: the stops act on the chain, but the returned servo torque is the servo's."""
    stop_a, stop_b = servo.stop_lines(phi, dphi, dt)
    if not stop_b.any():
        return solve

    def solve_with_stops(a, b):
        return solve(a + stop_a, b + stop_b)
    return solve_with_stops


def _new_velocities(solve, matrix, momentum, joint_map, dt, a, b):
    """Solve the step with mid-step servo torques tau = a + b * dphi_new: ``(zd_new, dphi_new)``.

    ``(A - dt J diag(b) J^T) zd_new = r + dt J a``, with ``A = M_z + dt/2 K`` (``matrix``)
    and ``r = (M_z - dt/2 K) zd + dt (Q_explicit - bias)`` (``momentum``), J = ``joint_map``.
    """
    matrix = matrix.copy()
    matrix[..., 2:, 2:] -= dt * (joint_map * b[..., None, :]) @ joint_map.T
    rhs = momentum.copy()
    rhs[..., 2:] += dt * (a @ joint_map.T)
    zd_new = solve(matrix, rhs)
    return zd_new, zd_new[..., 3:] - zd_new[..., 2:-1]


def _mid_step_pd(servo, phi, dphi, q_mid, dq_mid, dt):
    """The PD law at mid-step, affine in dphi_new: ``(pd_a, pd_b)``; q_mid, dq_mid: the mean of
    the start and end references."""
    pd_a = servo.kp * (q_mid - phi - 0.25 * dt * dphi) + servo.kd * (dq_mid - 0.5 * dphi)
    return pd_a, -(0.5 * servo.kd + 0.25 * dt * servo.kp)


def servo_step(model, friction, servo, z, zd, q_ref, dq_ref, dt, *, q_start, dq_start, zd_prev):
    """Advance ``(z, zd)`` by ``dt`` (s) with the servo tracking the reference.

    Shapes: z, zd, zd_prev (..., n+2); q_ref, dq_ref, q_start, dq_start (..., n-1) in rad,
    rad/s: the reference at the end and at the start of the step (the previous step's
    end reference). zd_prev: the velocity one step before (for the explicit terms'
    extrapolation). On a first step without a history pass zd and the end reference.
    Returns ``(z_new, zd_new, tau)``: tau (N*m, (..., n-1)) is the servo law at the end
    state ``(z_new, zd_new)`` and ``(q_ref, dq_ref)``.
    """
    half = 0.5 * dt
    z_half = z + half * zd
    w = 1.5 * zd - 0.5 * zd_prev                    # mid-step velocity, extrapolated (AB2)
    cos, sin = np.cos(z_half[..., 2:]), np.sin(z_half[..., 2:])
    mass = _mass(model, servo, cos, sin)
    explicit = -chain.bias_force(model, cos, sin, w[..., 2:])
    if friction.is_linear:
        damping = half * viscous_damping(model, friction, cos, sin)
        matrix, momentum = mass + damping, _matvec(mass - damping, zd) + dt * explicit
    else:
        force, _ = chain.friction_force(model, friction, chain.link_velocities(model, w, cos, sin), cos, sin)
        matrix, momentum = mass, _matvec(mass, zd) + dt * (explicit + force)
    joint_map = model.joint_map

    def solve(a, b):
        return _new_velocities(_solve, matrix, momentum, joint_map, dt, a, b)

    phi, dphi = np.diff(z[..., 2:], axis=-1), np.diff(zd[..., 2:], axis=-1)
    pd_a, pd_b = _mid_step_pd(servo, phi, dphi, 0.5 * (q_start + q_ref), 0.5 * (dq_start + dq_ref), dt)
    zd_new, _ = _active_set_solve(pd_a, pd_b, _mid_step_bounds(servo, dphi), dphi,
                                  _with_stops(solve, servo, phi, dphi, dt))
    z_new = z_half + half * zd_new
    tau = servo.torque(np.diff(z_new[..., 2:], axis=-1), np.diff(zd_new[..., 2:], axis=-1), q_ref, dq_ref)
    return z_new, zd_new, tau


class ServoStepWorkspace:
    """:func:`servo_step` for one state (z, zd of shape (n+2,)), with preallocated work arrays.

    The same equations, arranged for ~25 NumPy calls instead of ~130 (each costs
    ~0.5-1 us, which dominates at n = 9). Planar vectors of the links are complex
    numbers ``x + iy``, ``e_k = exp(i theta_k)`` at z_half. ``B zd = sqrt(m) V`` with the
    links' world CM velocities ``V_i = dx + i dy + sum_k lever_ik i omega_k e_k``. Per
    link, viscous friction is ``F/m = -D V`` with ``D v = c v + d e^2 conj(v)``
    (``c = (C_T + C_N)/2``, ``d = (C_T - C_N)/2``, the corrected Eq. 11), and the step's
    ``S = 1 + dt/2 D`` is diagonal in the link's axes (``1 + dt/2 C_T``, ``1 + dt/2 C_N``),
    so ``S^(1/2)``, ``S^(-1/2)`` are of the same form ``a v + b e^2 conj(v)``. The
    system matrix (without the constant rotation, rotor and PD parts) is
    ``Bs^T Bs`` with ``Bs = S^(1/2) B``, and the right-hand side ``B^T X`` (``X = (1 -
    dt/2 D) V + dt sum_k lever_ik w_k^2 e_k``, the last term the bias force at the
    extrapolated rates w) is ``Bs^T P`` with ``P = S^(-1/2) X``; both come from one
    product ``[Bs^T; P^T] [Bs^T; P^T]^T``. Each entry of ``Bs^T``, of the map from zd to
    P and of the map from w^2 to P is ``c1 f_r + c2 conj(f_r) e_i^2`` with constants
    c1, c2 and ``f_r`` 1 or ``e_k`` (row r). Coulomb friction (``S = 1``) goes through
    :meth:`FrictionModel.link_forces` at the extrapolated velocity. Everything linear in
    ``s = [z, zd, zd_prev, q_ref, dq_ref, q_start, dq_start, 1]`` is one constant matrix
    product: the exponents of ``f_r``, ``conj(f_r)`` and ``e_i^2``, ``[zd, w]``, the
    rotation rows (rotation momentum, viscous friction torque, PD impulse), the PD
    torques and the envelope test. While every joint keeps a margin inside its envelope
    (the mid-step torque at the old and the mid-step speed, the end torque at the new
    speed) the PD law holds and its stiffness is a constant matrix; otherwise the
    reference active-set pass runs. The system matrix is symmetric positive definite:
    Cholesky (LAPACK ``dposv``).
    """

    def __init__(self, model, friction, servo, dt: float):
        self.model, self.friction, self.servo, self.dt = model, friction, servo, float(dt)
        n, nz, nj = model.n_links, model.nq, model.n_joints
        self._n_joints, self._half = nj, 0.5 * self.dt
        self._root_m = root_m = float(np.sqrt(model.link_mass))
        self._viscous = friction.is_linear
        axes = np.ones(2)                                              # S along t, n
        if self._viscous:
            axes = 1.0 + self._half * np.array([friction.c_t, friction.c_n])
        root = np.sqrt(axes)
        impulse = (2.0 - axes) / root                                  # S^(-1/2) (1 - dt/2 D)

        def pair(values):                                              # (a, b) of a v + b e^2 conj(v)
            return (values[0] + values[1]) / 2.0, (values[0] - values[1]) / 2.0
        # c1, c2 of [Bs^T; P slot; map zd -> P; map w^2 -> P], rows x, y, theta_1.., pad.
        self._c1 = np.zeros((3, nz + 1, n), dtype=complex)
        self._c2 = np.zeros((3, nz + 1, n), dtype=complex)
        for block, (a, b) in enumerate((pair(root), pair(impulse))):
            self._c1[block, 0], self._c2[block, 0] = root_m * a, root_m * b
            self._c1[block, 1], self._c2[block, 1] = 1j * root_m * a, -1j * root_m * b
            self._c1[block, 2:nz] = 1j * root_m * a * model.lever.T
            self._c2[block, 2:nz] = -1j * root_m * b * model.lever.T
        a, b = pair(1.0 / root)
        self._c1[2, 2:nz] = self.dt * root_m * a * model.lever.T
        self._c2[2, 2:nz] = self.dt * root_m * b * model.lever.T
        self._pd_b = -(0.5 * servo.kd + 0.25 * self.dt * servo.kp)
        joint_stiffness = model.joint_map @ model.joint_map.T
        spin = model.link_inertia
        if self._viscous:
            spin += self._half * model.link_mass * friction.c_n * friction.torque_factor(model.link_length)
        self._matrix_rest = np.zeros((nz, nz))                         # A - Bs^T Bs
        self._matrix_rest[2:, 2:] = np.eye(n) * spin + servo.rotor_inertia * joint_stiffness
        self._pd_matrix_rest = self._matrix_rest.copy()                # ... - dt J diag(pd_b) J^T
        self._pd_matrix_rest[2:, 2:] -= self.dt * self._pd_b * joint_stiffness
        self._torque_impulse = np.zeros((nz, nj))                      # dt [0; 0; J]
        self._torque_impulse[2:] = self.dt * model.joint_map
        self._linear, self._post, sizes = self._linear_maps()
        self._torque_room = servo.torque_limit * (1.0 - _ENVELOPE_MARGIN)
        self._stop_angle = servo.stop_angle
        # Work arrays, and views into them that stay valid.
        self._state = np.empty(self._linear.shape[1])
        self._state[-1] = 1.0
        rows = self._linear.shape[0]
        self._linear_out = np.empty(rows + 6 * nj)                     # then the post-step torques
        self._linear_rows, self._post_rows = self._linear_out[:rows], self._linear_out[rows:]
        parts = np.split(self._linear_out, np.cumsum(sizes))
        self._exponent = parts[0].view(complex)
        self._u, self._rotation, self._post_const = parts[1], parts[2], parts[3]
        self._w = self._u[nz + 1:]                                     # w, squared in place
        self._checks = self._linear_out[rows - 3 * nj:]                # explicit test, post-step torques
        self._exp = np.empty(2 * (nz + 1) + n, dtype=complex)
        self._f_column = self._exp[:nz + 1].reshape(nz + 1, 1)
        self._conj_f_column = self._exp[nz + 1:2 * nz + 2].reshape(nz + 1, 1)
        self._e, self._e2 = self._exp[2:nz], self._exp[2 * nz + 2:]
        self._conj_f_e2 = np.empty((nz + 1, n), dtype=complex)
        self._term2 = np.empty((3, nz + 1, n), dtype=complex)
        self._blocks = np.zeros((3, nz + 1, n), dtype=complex)
        blocks = self._blocks.view(float)                              # (3, nz + 1, 2n)
        self._products = blocks[0]                                     # [Bs^T; P^T]
        self._velocity_map = blocks[0, :nz]
        self._p_map = blocks[1:].reshape(2 * (nz + 1), 2 * n)          # [zd, w^2] -> P
        assert np.shares_memory(self._p_map, self._blocks)
        self._friction = np.zeros(2 * n)                                # Coulomb: sqrt(m) dt F/m
        self._friction_c = self._friction.view(complex)
        self._gram = np.empty((nz + 1, nz + 1))
        self._mass, self._momentum = self._gram[:nz, :nz], self._gram[:nz, nz]

    def _linear_maps(self):
        """(rows of the linear part in s, post-step torque rows in zd_new, sizes of the row groups).

        Row groups: exponents (interleaved re, im) of f_r, conj(f_r), e_i^2; ``[zd, 0, w, 0]``;
        the rotation rows; the post-step torques' parts in s; the explicit envelope test.
        """
        model, servo, dt = self.model, self.servo, self.dt
        n, nz, nj = model.n_links, model.nq, model.n_joints
        joint_map = model.joint_map
        z_cols, zd_cols, prev_cols = np.arange(nz), nz + np.arange(nz), 2 * nz + np.arange(nz)
        q_ref, dq_ref, q_start, dq_start = (3 * nz + k * nj + np.arange(nj) for k in range(4))
        width = 3 * nz + 4 * nj + 1
        half_theta = np.zeros((n, width))                              # theta + dt/2 omega
        half_theta[:, z_cols[2:]] = np.eye(n)
        half_theta[:, zd_cols[2:]] = self._half * np.eye(n)
        row_exponent = np.zeros((nz + 1, width))
        row_exponent[2:nz] = half_theta
        imag = np.concatenate([row_exponent, -row_exponent, 2.0 * half_theta])
        exponents = np.zeros((2 * len(imag), width))
        exponents[1::2] = imag
        velocities = np.zeros((2 * nz + 2, width))                     # [zd, 0, w, 0]
        velocities[:nz, zd_cols] = np.eye(nz)
        velocities[nz + 1:2 * nz + 1, zd_cols] = 1.5 * np.eye(nz)
        velocities[nz + 1:2 * nz + 1, prev_cols] = -0.5 * np.eye(nz)
        phi = np.zeros((nj, width))
        phi[:, z_cols[2:]] = joint_map.T
        speed = np.zeros((nj, width))                                  # dphi
        speed[:, zd_cols[2:]] = joint_map.T
        eye = np.eye(nj)
        pd = -servo.kp * (phi + 0.25 * dt * speed) - 0.5 * servo.kd * speed   # pd_a, mid-step
        for columns, gain in ((q_ref, servo.kp), (q_start, servo.kp), (dq_ref, servo.kd),
                              (dq_start, servo.kd)):
            pd[:, columns] += 0.5 * gain * eye
        end = -servo.kp * (phi + 0.5 * dt * speed)                     # pe_a, end of step
        end[:, q_ref] += servo.kp * eye
        end[:, dq_ref] += servo.kd * eye
        spin = model.link_inertia
        if self._viscous:
            spin -= self._half * model.link_mass * self.friction.c_n * self.friction.torque_factor(
                model.link_length)
        rotation = self._torque_impulse @ pd
        rotation[2:, zd_cols[2:]] += spin * np.eye(n) + servo.rotor_inertia * joint_map @ joint_map.T
        # The envelope test: all of |tau|, |tau + slope dq|, |slope dq| below the torque
        # limit (with the margin) puts every joint inside lower(dq) <= tau <= upper(dq).
        # Tested: the mid-step torque at dq = dphi (explicit, the active-set pass's start)
        # and at the mid-step speed after the step; the end torque at the new speed.
        slope = servo.torque_limit / servo.velocity_limit
        explicit = pd + self._pd_b * speed
        post_const = [pd, pd + 0.5 * slope * speed, 0.5 * slope * speed, end, end, 0.0 * speed]
        groups = [exponents, velocities, rotation, np.concatenate(post_const),
                  np.concatenate([explicit, explicit + slope * speed, slope * speed])]
        new_speed = joint_map.T @ np.eye(nz)[2:]                       # dphi_new from zd_new
        pe_b = -(servo.kd + 0.5 * dt * servo.kp)
        post = np.concatenate([self._pd_b * new_speed, (self._pd_b + 0.5 * slope) * new_speed,
                               0.5 * slope * new_speed, pe_b * new_speed, (pe_b + slope) * new_speed,
                               slope * new_speed])
        return np.concatenate(groups), post, [len(group) for group in groups[:-1]]

    def step(self, z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev):
        """:func:`servo_step` for one state; returns new arrays ``(z_new, zd_new, tau)``."""
        np.concatenate((z, zd, zd_prev, q_ref, dq_ref, q_start, dq_start, _ONE), out=self._state)
        np.matmul(self._linear, self._state, out=self._linear_rows)
        np.exp(self._exponent, out=self._exp)
        np.multiply(self._c1, self._f_column, out=self._blocks)
        friction_torque = None
        if self._viscous:
            np.multiply(self._conj_f_column, self._e2, out=self._conj_f_e2)
            np.multiply(self._c2, self._conj_f_e2, out=self._term2)
            self._blocks += self._term2
        else:
            friction_torque = self._coulomb_impulse()
        np.square(self._w, out=self._w)
        products = self._products
        np.matmul(self._u, self._p_map, out=products[-1])
        if not self._viscous:
            products[-1] += self._friction
        np.matmul(products, products.T, out=self._gram)
        # Both arrays are fresh and may be overwritten; the transpose of the symmetric matrix
        # is in Fortran order, which saves LAPACK a copy.
        _, zd_new, info = lapack.dposv((self._mass + self._pd_matrix_rest).T,
                                       self._right_hand_side(friction_torque), overwrite_a=1, overwrite_b=1)
        nj = self._n_joints
        if info == 0:
            post = np.matmul(self._post, zd_new, out=self._post_rows)
            post += self._post_const
            if np.abs(self._checks).max() < self._torque_room and self._stop_free(z, zd):
                z_new = zd + zd_new
                z_new *= self._half
                z_new += z
                return z_new, zd_new, post[3 * nj:4 * nj].copy()
        # Some joint is at or near its envelope or a stop: the reference active-set pass.
        pd_a = self._post_const[:nj].copy()
        matrix = self._mass + self._matrix_rest
        momentum = self._right_hand_side(friction_torque) - self._torque_impulse @ pd_a
        omega = zd[2:]
        dphi = omega[1:] - omega[:-1]

        def solve(a, b):
            return _new_velocities(_cholesky_solve, matrix, momentum, self.model.joint_map, self.dt, a, b)
        zd_new, _ = _active_set_solve(pd_a, self._pd_b, _mid_step_bounds(self.servo, dphi), dphi,
                                      _with_stops(solve, self.servo, np.diff(z[2:]), dphi, self.dt))
        z_new = z + self._half * (zd + zd_new)
        tau = self.servo.torque(np.diff(z_new[2:]), np.diff(zd_new[2:]), q_ref, dq_ref)
        return z_new, zd_new, tau

    def _stop_free(self, z, zd) -> bool:
        """No joint near a stop (skipped, 0 NumPy calls, without stops)."""
        if self._stop_angle == np.inf:
            return True
        return self.servo.stop_free(np.diff(z[2:]), np.diff(zd[2:]), self.dt)

    def _right_hand_side(self, friction_torque):
        """A new array: ``(M_z - dt/2 K) zd - dt bias`` (+ Coulomb) plus the PD impulse of ``pd_a``."""
        rhs = self._momentum + self._rotation
        if friction_torque is not None:
            rhs[2:] += friction_torque
        return rhs

    def _coulomb_impulse(self):
        """Fill sqrt(m) dt F/m at the extrapolated velocity w; return dt tau_cm (N*m*s) of every link."""
        nz = self.model.nq
        w = self._w[:nz]
        e = self._e
        velocity = (w @ self._velocity_map).view(complex)              # sqrt(m) V at w
        link_velocity = velocity * np.conj(e) / self._root_m           # v_t + i v_n, link frames
        f_t, f_n, tau, _ = self.friction.link_forces(self.model, link_velocity.real, link_velocity.imag,
                                                     w[2:])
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
    q, dq = np.diff(z[..., 2:], axis=-1), np.diff(zd[..., 2:], axis=-1)
    tau = servo.torque(q, dq, q_ref, dq_ref)
    force[..., 2:] += (tau + servo.stop_torque(q, dq)) @ model.joint_map.T
    return _solve(mass, force), tau, friction_power
