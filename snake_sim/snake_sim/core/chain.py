"""Closed-form, vectorised dynamics terms of the planar chain in absolute coordinates.

The recursive algorithms in :mod:`.dynamics` (``rnea``, ``crba``, ``aba``) loop over
bodies; for the time-critical paths (fixed-step integration, batched studies)
the same quantities are written here in closed form over NumPy arrays, which
is much cheaper in Python. Tests check them against ``crba``/``rnea``.

State in absolute coordinates (see :mod:`.model`): ``z = [x, y, theta_1..theta_n]``
and ``zd = dz/dt``; ``x, y`` the tail tip. Every function takes arrays with any
leading batch shape ``(...)``; ``cos``, ``sin`` are ``cos(theta)``, ``sin(theta)``
of shape ``(..., n)``. With ``e_k = (cos, sin)(theta_k)`` and link CM positions
``r_i = p + sum_k lever[i, k] e_k``:

    M_z = [[m_tot I2, m S_k e_k^perp], [., G_kl cos(theta_k - theta_l)]]
    bias_z(theta_l) = -sum_k G'_lk omega_k^2 sin(theta_k - theta_l)

with ``G = m lever^T lever + I_cm``, ``G' = m lever^T lever``, ``S = lever^T 1``.
"""
from __future__ import annotations

import dataclasses

import numpy as np


def _dot(rows: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``rows @ matrix`` for rows of shape (..., n), as one 2-D product (NumPy's stacked
    matmul over many tiny matrices is much slower than a single GEMM)."""
    return (rows.reshape(-1, rows.shape[-1]) @ matrix).reshape(rows.shape[:-1] + matrix.shape[1:])


@dataclasses.dataclass(frozen=True)
class LinkVelocities:
    """Per-link velocities, shape (..., n): world CM velocity (m/s), link-frame components."""
    vx: np.ndarray
    vy: np.ndarray
    v_t: np.ndarray    # along the link (towards the head)
    v_n: np.ndarray    # across the link (to its left)
    omega: np.ndarray  # rad/s


def link_cm_positions(model, z: np.ndarray, cos: np.ndarray, sin: np.ndarray):
    """World CM positions (m) of every link: (x, y), each of shape (..., n)."""
    return (z[..., 0:1] + _dot(cos, model.lever.T), z[..., 1:2] + _dot(sin, model.lever.T))


def link_velocities(model, zd: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> LinkVelocities:
    """CM velocities of every link from the absolute velocities ``zd``."""
    omega = zd[..., 2:]
    vx = zd[..., 0:1] - _dot(omega * sin, model.lever.T)
    vy = zd[..., 1:2] + _dot(omega * cos, model.lever.T)
    return LinkVelocities(vx, vy, vx * cos + vy * sin, vy * cos - vx * sin, omega)


def kinetic_energy(model, vel: LinkVelocities) -> np.ndarray:
    """J, translation plus rotation of every link, shape (...)."""
    return 0.5 * (model.link_mass * np.sum(vel.vx ** 2 + vel.vy ** 2, axis=-1)
                  + model.link_inertia * np.sum(vel.omega ** 2, axis=-1))


def mass_matrix(model, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """M_z(theta), kg / kg*m / kg*m^2, shape (..., n+2, n+2), symmetric positive definite."""
    n = model.n_links
    out = np.zeros(cos.shape[:-1] + (n + 2, n + 2))
    out[..., 0, 0] = out[..., 1, 1] = model.total_mass
    moment = model.link_mass * model.lever_sums
    out[..., 0, 2:] = out[..., 2:, 0] = -moment * sin
    out[..., 1, 2:] = out[..., 2:, 1] = moment * cos
    out[..., 2:, 2:] = model.theta_inertia * (cos[..., :, None] * cos[..., None, :]
                                              + sin[..., :, None] * sin[..., None, :])
    return out


def mass_times(model, cos: np.ndarray, sin: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """``M_z(theta) @ acc`` without forming M_z (O(n^2) per sample), shape (..., n+2)."""
    theta_acc = acc[..., 2:]
    moment = model.link_mass * model.lever_sums
    out = np.empty(np.broadcast_shapes(cos.shape[:-1], acc.shape[:-1]) + (model.n_links + 2,))
    out[..., 0] = model.total_mass * acc[..., 0] - np.sum(moment * sin * theta_acc, axis=-1)
    out[..., 1] = model.total_mass * acc[..., 1] + np.sum(moment * cos * theta_acc, axis=-1)
    out[..., 2:] = (moment * (cos * acc[..., 1:2] - sin * acc[..., 0:1])
                    + cos * _dot(cos * theta_acc, model.theta_inertia)
                    + sin * _dot(sin * theta_acc, model.theta_inertia))
    return out


def bias_force(model, cos: np.ndarray, sin: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Centrifugal/Coriolis generalised force on z (N, N*m): ``M_z zdd + bias = Q``."""
    w2 = omega * omega
    moment = model.link_mass * model.lever_sums
    out = np.empty(cos.shape[:-1] + (model.n_links + 2,))
    out[..., 0] = -np.sum(moment * w2 * cos, axis=-1)
    out[..., 1] = -np.sum(moment * w2 * sin, axis=-1)
    out[..., 2:] = sin * _dot(w2 * cos, model.coupling) - cos * _dot(w2 * sin, model.coupling)
    return out


def friction_force(model, friction, vel: LinkVelocities, cos: np.ndarray, sin: np.ndarray):
    """Ground friction as a generalised force on z and its power.

    Returns ``(Q, power)``: Q of shape (..., n+2) in N, N*m; power (W, <= 0) of shape (...).
    """
    f_t, f_n, tau, power = friction.link_forces(model, vel.v_t, vel.v_n, vel.omega)
    fx = f_t * cos - f_n * sin
    fy = f_t * sin + f_n * cos
    out = np.empty(fx.shape[:-1] + (model.n_links + 2,))
    out[..., 0] = fx.sum(axis=-1)
    out[..., 1] = fy.sum(axis=-1)
    out[..., 2:] = cos * _dot(fy, model.lever) - sin * _dot(fx, model.lever) + tau
    return out, power.sum(axis=-1)


def com_state(model, z, zd, cos, sin):
    """(com_position (..., 2) m, com_velocity (..., 2) m/s) of the uniform chain."""
    rx, ry = link_cm_positions(model, z, cos, sin)
    vel = link_velocities(model, zd, cos, sin)
    position = np.stack([rx.mean(axis=-1), ry.mean(axis=-1)], axis=-1)
    velocity = np.stack([vel.vx.mean(axis=-1), vel.vy.mean(axis=-1)], axis=-1)
    return position, velocity


def joint_torques_from_residual(residual_z: np.ndarray) -> np.ndarray:
    """Joint torques (N*m, (..., n-1)) from a generalised force on z: joint j carries
    the sum over the links on its head side (``T^T`` restricted to the joints)."""
    theta_part = residual_z[..., 3:]
    return np.flip(np.cumsum(np.flip(theta_part, -1), axis=-1), -1)
