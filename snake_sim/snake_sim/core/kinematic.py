"""Kinematic drive mode: the joints follow a prescribed trajectory, the free base is integrated.

With the joint motion known in advance, everything that depends on the body
shape alone is computed for all samples at once (vectorised). Only the base is
integrated step by step, in link 1's body frame, where its equations are
rotation- and translation-free (Euler-Poincare on SE(2)):

    h = K(psi) xi + k(psi, dpsi)       body-frame momentum [P_x, P_y, H_tail]
    dP_x/dt = F_x + Omega P_y,  dP_y/dt = F_y - Omega P_x,  dH/dt = tau_tail - (u P_y - w P_x)

with ``xi = [u, w, Omega]`` (tail-tip velocity in link 1's frame, m/s; link 1's
angular velocity, rad/s), ``K`` the locked inertia about the tail tip, ``k`` the
momentum of the shape change, ``psi`` the link headings relative to link 1 and
``(F, tau_tail)`` the friction resultant and its moment about the tail tip, in
link 1's frame. These are the base rows ``T_b^T`` of the absolute-coordinate
equations of :mod:`.chain`. The pose follows from ``dtheta_1/dt = Omega`` and
``d(x, y)/dt = R(theta_1) (u, w)``; it does not feed back, so it is integrated
afterwards, vectorised, from the RK4 stage velocities (exactly the RK4 result
for the full 6-state system).

The step loop runs on plain numbers so that the same code advances a single
rollout on Python floats (no NumPy call overhead per step) and a batch on
arrays of shape (B,).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import chain

N_BASE = 3


def base_reduce(vector_z: np.ndarray) -> np.ndarray:
    """``T_b^T v``: a generalised force on z -> on the base (x, y, theta_1)."""
    return np.stack([vector_z[..., 0], vector_z[..., 1], vector_z[..., 2:].sum(axis=-1)], axis=-1)


def base_expand(xi: np.ndarray, dpsi: np.ndarray) -> np.ndarray:
    """zd (or zdd) in link 1's frame from the base part xi and the shape part: ``[u, w, Omega + dpsi_k]``."""
    return np.concatenate([xi[..., :2], xi[..., 2:3] + dpsi], axis=-1)


def relative_headings(phi: np.ndarray) -> np.ndarray:
    """psi (rad, (..., n)): link headings relative to link 1 from joint angles (..., n-1).

    Linear, so it maps joint velocities and accelerations the same way."""
    zero = np.zeros(phi.shape[:-1] + (1,))
    return np.concatenate([zero, np.cumsum(phi, axis=-1)], axis=-1)


@dataclasses.dataclass(frozen=True)
class ShapeTerms:
    """Shape-only coefficients of the base equations at each sample, leading shape (...).

    ``xi = velocity_gain @ h + velocity_offset`` (velocity_gain = K^-1). Viscous
    friction on the base is ``friction_offset + friction_gain @ h`` (N, N, N*m about
    the tail tip); for Coulomb friction the link-frame velocities (v_t, v_n, omega)
    are ``link_velocity_offset + link_velocity_gain @ xi`` and, by virtual power, the
    base force is ``link_velocity_gain^T @ [f_t, f_n, tau_cm]``.
    """
    velocity_gain: np.ndarray         # (..., 3, 3)
    velocity_offset: np.ndarray       # (..., 3)
    friction_offset: np.ndarray | None   # (..., 3), viscous only
    friction_gain: np.ndarray | None     # (..., 3, 3), viscous only
    cos: np.ndarray                   # (..., n), of psi
    sin: np.ndarray
    link_velocity_offset: np.ndarray | None  # (..., 3n): [v_t of each link, v_n, omega]; Coulomb only
    link_velocity_gain: np.ndarray | None    # (..., 3n, 3); Coulomb only

    def __getitem__(self, index) -> ShapeTerms:
        """The terms at some samples (indexing the leading axes)."""
        return ShapeTerms(*(None if value is None else value[index]
                            for value in (getattr(self, f.name) for f in dataclasses.fields(self))))


def shape_terms(model, friction, psi: np.ndarray, dpsi: np.ndarray) -> ShapeTerms:
    """The coefficients at shape ``psi`` (rad) and shape rate ``dpsi`` (rad/s), shape (..., n).

    In link 1's frame, with link CMs at ``rho_i`` from the tail tip and moving at
    ``V_i = nu + Omega z x rho_i + g_i`` (g_i from the shape change), summing over links:
    ``K = [[m_tot I, m S.e_perp], [., c.Gc + s.Gs]]`` (the base block of M_z) and, for
    viscous friction ``f_i = -m D_i V_i`` with ``D_i = c^2 C_T + s^2 C_N, ...`` (the
    corrected Eq. 11) and ``tau_i = -C_N m kappa omega_i`` (Eq. 13, kappa = L^2/12):
    ``-dF/dxi = m sum [[D_i, D_i h_i], [h_i^T D_i, h_i^T D_i h_i + C_N kappa]]``, h_i = z x rho_i.
    """
    m, lever = model.link_mass, model.lever
    cos, sin = np.cos(psi), np.sin(psi)
    moment = m * model.lever_sums
    g_cos, g_sin = chain._dot(cos, model.theta_inertia), chain._dot(sin, model.theta_inertia)
    gain = _locked_inverse(model.total_mass, -np.sum(moment * sin, axis=-1), np.sum(moment * cos, axis=-1),
                           np.sum(cos * g_cos + sin * g_sin, axis=-1))
    shape_momentum = np.stack([-np.sum(moment * sin * dpsi, axis=-1), np.sum(moment * cos * dpsi, axis=-1),
                               np.sum((g_cos * cos + g_sin * sin) * dpsi, axis=-1)], axis=-1)
    offset = -_matvec(gain, shape_momentum)
    rho_x, rho_y = chain._dot(cos, lever.T), chain._dot(sin, lever.T)
    spin_x, spin_y = -rho_y, rho_x                                  # d V_i / d Omega
    shape_x, shape_y = -chain._dot(dpsi * sin, lever.T), chain._dot(dpsi * cos, lever.T)
    link_offset = link_gain = None
    if not friction.is_linear:
        link_offset = np.concatenate([shape_x * cos + shape_y * sin, shape_y * cos - shape_x * sin, dpsi],
                                     axis=-1)
        zero = np.zeros_like(cos)
        link_gain = np.concatenate([np.stack([cos, sin, spin_x * cos + spin_y * sin], axis=-1),    # v_t
                                    np.stack([-sin, cos, spin_y * cos - spin_x * sin], axis=-1),   # v_n
                                    np.stack([zero, zero, zero + 1.0], axis=-1)], axis=-2)         # omega
    if friction.is_linear:
        c_t, c_n = friction.c_t, friction.c_n
        d_xx, d_yy, d_xy = c_t * cos ** 2 + c_n * sin ** 2, c_t * sin ** 2 + c_n * cos ** 2, \
            (c_t - c_n) * cos * sin
        spin_dx, spin_dy = d_xx * spin_x + d_xy * spin_y, d_xy * spin_x + d_yy * spin_y
        shape_dx, shape_dy = d_xx * shape_x + d_xy * shape_y, d_xy * shape_x + d_yy * shape_y
        rotation = c_n * friction.torque_factor(model.link_length)
        damping = np.empty(gain.shape)
        damping[..., 0, 0], damping[..., 1, 1] = d_xx.sum(axis=-1), d_yy.sum(axis=-1)
        damping[..., 0, 1] = damping[..., 1, 0] = d_xy.sum(axis=-1)
        damping[..., 0, 2] = damping[..., 2, 0] = spin_dx.sum(axis=-1)
        damping[..., 1, 2] = damping[..., 2, 1] = spin_dy.sum(axis=-1)
        damping[..., 2, 2] = np.sum(spin_x * spin_dx + spin_y * spin_dy, axis=-1) + rotation * model.n_links
        damping *= m
        drag = m * np.stack([shape_dx.sum(axis=-1), shape_dy.sum(axis=-1),
                             np.sum(spin_x * shape_dx + spin_y * shape_dy, axis=-1)
                             + rotation * dpsi.sum(axis=-1)], axis=-1)
        f_offset = -drag - _matvec(damping, offset)
        f_gain = -np.einsum('...ij,...jk->...ik', damping, gain)
    else:
        f_offset = f_gain = None
    return ShapeTerms(gain, offset, f_offset, f_gain, cos, sin, link_offset, link_gain)


def _matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    return np.einsum('...ij,...j->...i', matrix, vector)


def _locked_inverse(mass: float, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Inverse of ``[[m, 0, a], [0, m, b], [a, b, c]]`` in closed form (Schur complement
    ``d = c - (a^2 + b^2)/m`` > 0, the rotational inertia about the CM): cheaper than
    LAPACK's batched inverse for millions of 3x3 matrices."""
    d = c - (a * a + b * b) / mass
    out = np.empty(a.shape + (N_BASE, N_BASE))
    out[..., 0, 0] = 1.0 / mass + a * a / (mass * mass * d)
    out[..., 1, 1] = 1.0 / mass + b * b / (mass * mass * d)
    out[..., 0, 1] = out[..., 1, 0] = a * b / (mass * mass * d)
    out[..., 0, 2] = out[..., 2, 0] = -a / (mass * d)
    out[..., 1, 2] = out[..., 2, 1] = -b / (mass * d)
    out[..., 2, 2] = 1.0 / d
    return out


def initial_momentum(terms: ShapeTerms) -> np.ndarray:
    """h (..., 3) of a base at rest (xi = 0)."""
    return np.linalg.solve(terms.velocity_gain, -terms.velocity_offset[..., None])[..., 0]


def _viscous_rates(terms: ShapeTerms, scalar: bool):
    """rate(j, h) -> (dh/dt, xi) at sample j, friction linear in h (precomputed rows)."""
    lead = terms.velocity_offset.shape[:-1]
    rows = np.concatenate([terms.velocity_gain.reshape(lead + (9,)), terms.velocity_offset,
                           terms.friction_offset, terms.friction_gain.reshape(lead + (9,))], axis=-1)
    rows = rows.tolist() if scalar else list(np.moveaxis(rows, -1, 1))    # per sample: 24 numbers

    def rate(j, h0, h1, h2):
        g00, g01, g02, g10, g11, g12, g20, g21, g22, o0, o1, o2, \
            f0, f1, f2, e00, e01, e02, e10, e11, e12, e20, e21, e22 = rows[j]
        u = g00 * h0 + g01 * h1 + g02 * h2 + o0
        w = g10 * h0 + g11 * h1 + g12 * h2 + o1
        om = g20 * h0 + g21 * h1 + g22 * h2 + o2
        return (f0 + e00 * h0 + e01 * h1 + e02 * h2 + om * h1,
                f1 + e10 * h0 + e11 * h1 + e12 * h2 - om * h0,
                f2 + e20 * h0 + e21 * h1 + e22 * h2 - (u * h1 - w * h0), u, w, om)
    return rate


def _coulomb_rates(model, friction, terms: ShapeTerms):
    """rate(j, h) -> (dh/dt, xi) at sample j, friction evaluated per stage (nonlinear).

    The link velocities' map from h is precomputed for every sample (A h + b): the
    rate runs 4 times per RK4 step in Python, on arrays of a few dozen numbers, so its
    cost is the count of numpy calls."""
    n = model.n_links
    offsets, link_gains = terms.velocity_offset, terms.link_velocity_gain
    # Row-vector forms (h @ M): the same lines serve h of shape (3,) and (B, 3), M of
    # shape (.., ..) and (B, .., ..).
    to_xi = np.swapaxes(terms.velocity_gain, -1, -2).copy()               # (..., 3, 3)
    to_links = np.swapaxes(link_gains @ terms.velocity_gain, -1, -2).copy()  # (..., 3, 3n)
    at_rest = (link_gains @ offsets[..., None])[..., 0] + terms.link_velocity_offset

    def rate(j, h0, h1, h2):
        h = np.array((h0, h1, h2)).T[..., None, :]               # (1, 3) or (B, 1, 3)
        xi = (h @ to_xi[j])[..., 0, :] + offsets[j]
        v = (h @ to_links[j])[..., 0, :] + at_rest[j]
        f_t, f_n, tau = friction.link_force_terms(model, v[..., :n], v[..., n:2 * n],
                                                  v[..., 2 * n:])
        force = (np.concatenate((f_t, f_n, tau), axis=-1)[..., None, :] @ link_gains[j])[..., 0, :]
        f0, f1, f2 = force[..., 0], force[..., 1], force[..., 2]
        u, w, om = xi[..., 0], xi[..., 1], xi[..., 2]
        return f0 + om * h1, f1 - om * h0, f2 - (u * h1 - w * h0), u, w, om
    return rate


def rate_function(model, friction, terms: ShapeTerms, scalar: bool):
    return _viscous_rates(terms, scalar) if friction.is_linear else _coulomb_rates(model, friction, terms)


def rk4_momentum(rate, h, n_steps: int, dt: float):
    """RK4 on h over ``n_steps`` steps; ``rate`` sampled at t_k, t_k + dt/2, t_k + dt (j = 2k, 2k+1, 2k+2).

    h: 3 floats or 3 arrays (B,). Returns (h at the n_steps + 1 steps, shape
    (K+1, 3[, B]); the stage velocities xi, shape (K, 4, 3[, B])).
    """
    half, sixth = 0.5 * dt, dt / 6.0
    h0, h1, h2 = h
    states, stages = [(h0, h1, h2)], []
    for j in range(0, 2 * n_steps, 2):
        a = rate(j, h0, h1, h2)
        b = rate(j + 1, h0 + half * a[0], h1 + half * a[1], h2 + half * a[2])
        c = rate(j + 1, h0 + half * b[0], h1 + half * b[1], h2 + half * b[2])
        d = rate(j + 2, h0 + dt * c[0], h1 + dt * c[1], h2 + dt * c[2])
        h0 = h0 + sixth * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
        h1 = h1 + sixth * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
        h2 = h2 + sixth * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
        states.append((h0, h1, h2))
        stages.append((a[3:], b[3:], c[3:], d[3:]))
    return np.array(states), np.array(stages).reshape((n_steps, 4, 3) + np.shape(h0))


def rk4_pose(stages: np.ndarray, pose, dt: float) -> np.ndarray:
    """(theta_1, x, y) at the K+1 steps from the RK4 stage velocities (K, 4, 3[, B]) and the
    initial pose (3[, B]): the RK4 update of d(theta_1)/dt = Omega, d(x, y)/dt = R(theta_1)(u, w)."""
    u, w, om = stages[:, :, 0], stages[:, :, 1], stages[:, :, 2]           # (K, 4[, B])
    weights = np.array([1.0, 2.0, 2.0, 1.0]).reshape((1, 4) + (1,) * (u.ndim - 2))
    steps = dt / 6.0 * np.sum(weights * om, axis=1)
    theta = pose[0] + np.concatenate([np.zeros((1,) + steps.shape[1:]), np.cumsum(steps, axis=0)])
    lead = np.array([0.0, 0.5, 0.5, 1.0]).reshape(weights.shape) * dt
    shifted = np.concatenate([np.zeros_like(om[:, :1]), om[:, :3]], axis=1)  # Omega of the previous stage
    stage_theta = theta[:-1, None] + lead * shifted
    c, s = np.cos(stage_theta), np.sin(stage_theta)
    out = [theta]
    for start, rate in ((pose[1], c * u - s * w), (pose[2], s * u + c * w)):
        step = dt / 6.0 * np.sum(weights * rate, axis=1)
        out.append(start + np.concatenate([np.zeros((1,) + step.shape[1:]), np.cumsum(step, axis=0)]))
    return np.stack(out, axis=1)                                              # (K+1, 3[, B])


def base_rates(model, friction, psi: np.ndarray, dpsi: np.ndarray, state) -> np.ndarray:
    """d/dt of (P_x, P_y, H, theta_1, x, y) at one shape (psi, dpsi of shape (n,)), for scipy."""
    terms = shape_terms(model, friction, psi[None, :], dpsi[None, :])
    h0, h1, h2, theta = (float(v) for v in state[:4])
    dh0, dh1, dh2, u, w, om = rate_function(model, friction, terms, scalar=True)(0, h0, h1, h2)
    c, s = np.cos(theta), np.sin(theta)
    return np.array([dh0, dh1, dh2, om, c * u - s * w, s * u + c * w], dtype=float)


def reconstruct(model, friction, h, pose, terms: ShapeTerms, psi, dpsi, ddpsi):
    """World state (z, zd) and joint torques at samples of the integrated base.

    h (..., 3), pose (..., 3) = (theta_1, x, y); terms, psi (rad), dpsi (rad/s), ddpsi (rad/s^2)
    at the same samples (shape (..., n)). The base acceleration comes from the base
    rows, ``K a_b = -T_b^T (M_z [0, 0, ddpsi] + bias - Q)``; the torques from the
    joint rows of ``M_z zdd + bias - Q`` (inverse dynamics, friction included).
    Returns z, zd (..., n+2) and tau (N*m, (..., n-1)).
    """
    xi = _matvec(terms.velocity_gain, h) + terms.velocity_offset
    zd_body = base_expand(xi, dpsi)
    vel = chain.link_velocities(model, zd_body, terms.cos, terms.sin)
    force, _ = chain.friction_force(model, friction, vel, terms.cos, terms.sin)
    force -= chain.bias_force(model, terms.cos, terms.sin, zd_body[..., 2:])
    known = base_expand(np.zeros(xi.shape), ddpsi)
    known_residual = chain.mass_times(model, terms.cos, terms.sin, known) - force
    base_acc = -_matvec(terms.velocity_gain, base_reduce(known_residual))
    zdd_body = base_expand(base_acc, ddpsi)
    residual = chain.mass_times(model, terms.cos, terms.sin, zdd_body) - force
    theta1 = pose[..., 0]
    c, s = np.cos(theta1), np.sin(theta1)
    z = np.concatenate([pose[..., 1:3], theta1[..., None] + psi], axis=-1)
    zd = np.concatenate([np.stack([c * xi[..., 0] - s * xi[..., 1], s * xi[..., 0] + c * xi[..., 1]], -1),
                         zd_body[..., 2:]], axis=-1)
    return z, zd, chain.joint_torques_from_residual(residual)

