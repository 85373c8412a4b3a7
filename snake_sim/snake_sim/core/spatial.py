"""Planar spatial vector algebra (Featherstone's 3-D planar vectors, spatial_v2 conventions).

Motion vectors (velocity, acceleration) are ``[omega_z, v_x, v_y]`` and force
vectors ``[n_z, f_x, f_y]``: angular first, as in the paper and Featherstone.
Pinocchio puts linear first (6-D): convert only through :func:`to_pinocchio`.
Every function accepts a leading batch shape ``(...)``.
"""
from __future__ import annotations

import numpy as np


def plnr(theta, r) -> np.ndarray:
    """X_B_A (3x3): motion transform from frame A to frame B, where B is A rotated by
    theta (rad) and translated by r (m, 2-vector in A coordinates). spatial_v2 ``plnr``."""
    theta = np.asarray(theta, dtype=float)
    r = np.asarray(r, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    rx, ry = r[..., 0], r[..., 1]
    out = np.zeros(np.broadcast_shapes(theta.shape, rx.shape) + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 0] = s * rx - c * ry
    out[..., 1, 1] = c
    out[..., 1, 2] = s
    out[..., 2, 0] = c * rx + s * ry
    out[..., 2, 1] = -s
    out[..., 2, 2] = c
    return out


def crm(v) -> np.ndarray:
    """Motion cross-product operator ``v x`` (3x3) of a planar motion vector."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def crf(v) -> np.ndarray:
    """Force cross-product operator ``v x*`` = ``-crm(v)^T``."""
    return -np.swapaxes(crm(v), -1, -2)


def mcI(mass: float, com, inertia_cm: float) -> np.ndarray:  # noqa: N802 (Featherstone's name)
    """Spatial inertia (3x3) of a planar body: mass (kg), CM at ``com`` (m, 2-vector
    in the body frame), inertia about the CM (kg*m^2). spatial_v2 ``mcI``."""
    cx, cy = float(com[0]), float(com[1])
    return np.array([[inertia_cm + mass * (cx * cx + cy * cy), -mass * cy, mass * cx],
                     [-mass * cy, mass, 0.0],
                     [mass * cx, 0.0, mass]])


def to_pinocchio(vector) -> np.ndarray:
    """Planar ``[angular_z, linear_x, linear_y]`` -> Pinocchio 6-D ``[linear(3), angular(3)]``.

    The one place where the angular-first/linear-first order is permuted
    (motion and force vectors alike).
    """
    vector = np.asarray(vector, dtype=float)
    out = np.zeros(vector.shape[:-1] + (6,))
    out[..., 0] = vector[..., 1]
    out[..., 1] = vector[..., 2]
    out[..., 5] = vector[..., 0]
    return out
