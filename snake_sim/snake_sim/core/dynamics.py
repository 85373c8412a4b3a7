"""Recursive rigid-body algorithms on the snake's kinematic tree (the paper's Eq. 3-6).

The tree (Featherstone's ``model.NB``, ``parent``, ``jtype``, ``Xtree``, ``I``) has
``nv = n + 2`` bodies, one per generalised coordinate of :mod:`.model`:
body 0 (prismatic along world x, massless), body 1 (prismatic y, massless),
body 2 = link 1 (revolute, the base heading), body 2+i = link i+1 on joint i.
So the free planar base is a chain of three 1-DoF joints, as in the Pinocchio
model used to test this module. Indices start at 0 here; link k of the paper
is body k+1, joint i of the paper is body i+2.

Paper -> code: V_i -> ``v[i]``, dV_i -> ``a[i]``, F_i -> ``f[i]``, J_i -> ``inertia[i]``,
P^T R^T -> ``X_up[i]`` (parent -> child motion transform), H_i -> ``S[i]``.
The joint torque is ``tau_i = S_i^T f_i`` (the paper's ``H_i^T F_i``).

All functions take q, v, a, tau of shape ``(..., nv)`` (any leading batch
shape) and external forces ``f_ext`` of shape ``(..., nv, 3)``: the force on
each body in its own frame (as Pinocchio's ``fext``), angular first. The plane
is horizontal: no gravity term.
"""
from __future__ import annotations

import functools

import numpy as np

from .spatial import crf, crm, mcI, plnr

PRISMATIC_X, PRISMATIC_Y, REVOLUTE = 'px', 'py', 'r'
_AXES = {PRISMATIC_X: np.array([0.0, 1.0, 0.0]), PRISMATIC_Y: np.array([0.0, 0.0, 1.0]),
         REVOLUTE: np.array([1.0, 0.0, 0.0])}


class KinematicTree:
    """Featherstone's model of the snake: ``joint_types``, ``parent``, ``X_tree``, ``inertia``."""

    def __init__(self, model):
        n, length = model.n_links, model.link_length
        self.nv = n + 2
        self.joint_types = (PRISMATIC_X, PRISMATIC_Y) + (REVOLUTE,) * n
        self.parent = tuple(range(-1, self.nv - 1))
        self.X_tree = np.stack([np.eye(3)] * 3 + [plnr(0.0, (length, 0.0))] * (n - 1))
        link = mcI(model.link_mass, (length / 2.0, 0.0), model.link_inertia)
        self.inertia = np.stack([np.zeros((3, 3))] * 2 + [link] * n)
        self.S = np.stack([_AXES[kind] for kind in self.joint_types])


@functools.lru_cache(maxsize=32)
def kinematic_tree(model) -> KinematicTree:
    return KinematicTree(model)


def jcalc(joint_type: str, q):
    """(X_J, S): joint transform (..., 3, 3) and motion subspace (3,) of a 1-DoF planar
    joint at position q (m for prismatic, rad for revolute). spatial_v2 ``jcalc``."""
    q = np.asarray(q, dtype=float)
    zero = np.zeros_like(q)
    if joint_type == REVOLUTE:
        transform = plnr(q, np.stack([zero, zero], axis=-1))
    elif joint_type == PRISMATIC_X:
        transform = plnr(zero, np.stack([q, zero], axis=-1))
    elif joint_type == PRISMATIC_Y:
        transform = plnr(zero, np.stack([zero, q], axis=-1))
    else:
        raise ValueError(f'unknown joint type {joint_type!r}')
    return transform, _AXES[joint_type]


def X_up(model, q) -> np.ndarray:  # noqa: N802 (Featherstone's name)
    """Parent -> child motion transforms ``X_J(q_i) X_tree[i]``, shape (..., nv, 3, 3)."""
    tree = kinematic_tree(model)
    q = np.asarray(q, dtype=float)
    return np.stack([jcalc(kind, q[..., i])[0] @ tree.X_tree[i]
                     for i, kind in enumerate(tree.joint_types)], axis=-3)


def _mv(matrix, vector):
    return np.einsum('...ij,...j->...i', matrix, vector)


def _mtv(matrix, vector):
    return np.einsum('...ji,...j->...i', matrix, vector)


def body_velocities(model, q, v) -> np.ndarray:
    """Spatial velocity of every body in its own frame, shape (..., nv, 3)."""
    tree, xup = kinematic_tree(model), X_up(model, q)
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    for i in range(tree.nv):
        joint = tree.S[i] * v[..., i, None]
        out[..., i, :] = joint if i == 0 else _mv(xup[..., i, :, :], out[..., i - 1, :]) + joint
    return out


def rnea(model, q, v, a, f_ext=None) -> np.ndarray:
    """Inverse dynamics: generalised forces tau (..., nv) for accelerations a (spatial_v2 ``ID``).

    Velocities and accelerations tail to head (Eq. 3, 5), forces head to tail (Eq. 6).
    """
    tree, xup = kinematic_tree(model), X_up(model, q)
    v, a = np.asarray(v, dtype=float), np.asarray(a, dtype=float)
    vel = np.zeros(v.shape + (3,))
    force = np.zeros(v.shape + (3,))
    acc_parent = vel_parent = None
    for i in range(tree.nv):
        joint_vel = tree.S[i] * v[..., i, None]
        acc = tree.S[i] * a[..., i, None]
        if i == 0:
            vel[..., i, :] = joint_vel
        else:
            x = xup[..., i, :, :]
            vel[..., i, :] = _mv(x, vel_parent) + joint_vel
            acc = acc + _mv(x, acc_parent) + _mv(crm(vel[..., i, :]), joint_vel)
        momentum = _mv(tree.inertia[i], vel[..., i, :])
        force[..., i, :] = _mv(tree.inertia[i], acc) + _mv(crf(vel[..., i, :]), momentum)
        vel_parent, acc_parent = vel[..., i, :], acc
    if f_ext is not None:
        force = force - np.asarray(f_ext, dtype=float)
    tau = np.zeros(v.shape)
    for i in range(tree.nv - 1, -1, -1):
        tau[..., i] = force[..., i, :] @ tree.S[i]
        if i > 0:
            force[..., i - 1, :] += _mtv(xup[..., i, :, :], force[..., i, :])
    return tau


def crba(model, q) -> np.ndarray:
    """Joint-space mass matrix M(q) (..., nv, nv), full and symmetric (spatial_v2 ``HandC``)."""
    tree, xup = kinematic_tree(model), X_up(model, q)
    q = np.asarray(q, dtype=float)
    composite = np.broadcast_to(tree.inertia, q.shape + (3, 3)).copy()
    for i in range(tree.nv - 1, 0, -1):
        x = xup[..., i, :, :]
        composite[..., i - 1, :, :] += np.swapaxes(x, -1, -2) @ composite[..., i, :, :] @ x
    mass = np.zeros(q.shape + (tree.nv,))
    for i in range(tree.nv):
        fh = composite[..., i, :, :] @ tree.S[i]
        mass[..., i, i] = fh @ tree.S[i]
        for j in range(i, 0, -1):
            fh = _mtv(xup[..., j, :, :], fh)
            mass[..., i, j - 1] = mass[..., j - 1, i] = fh @ tree.S[j - 1]
    return mass


def aba(model, q, v, tau, f_ext=None) -> np.ndarray:
    """Forward dynamics by the articulated-body algorithm (spatial_v2 ``FDab``): a (..., nv)."""
    tree, xup = kinematic_tree(model), X_up(model, q)
    v, tau = np.asarray(v, dtype=float), np.asarray(tau, dtype=float)
    nv = tree.nv
    vel = np.zeros(v.shape + (3,))
    bias_acc = np.zeros(v.shape + (3,))
    art_inertia = np.broadcast_to(tree.inertia, v.shape + (3, 3)).copy()
    art_bias = np.zeros(v.shape + (3,))
    for i in range(nv):
        joint_vel = tree.S[i] * v[..., i, None]
        if i == 0:
            vel[..., i, :] = joint_vel
        else:
            vel[..., i, :] = _mv(xup[..., i, :, :], vel[..., i - 1, :]) + joint_vel
            bias_acc[..., i, :] = _mv(crm(vel[..., i, :]), joint_vel)
        art_bias[..., i, :] = _mv(crf(vel[..., i, :]), _mv(tree.inertia[i], vel[..., i, :]))
    if f_ext is not None:
        art_bias = art_bias - np.asarray(f_ext, dtype=float)
    U = np.zeros(v.shape + (3,))
    D = np.zeros(v.shape)
    u = np.zeros(v.shape)
    for i in range(nv - 1, -1, -1):
        U[..., i, :] = art_inertia[..., i, :, :] @ tree.S[i]
        D[..., i] = U[..., i, :] @ tree.S[i]
        u[..., i] = tau[..., i] - art_bias[..., i, :] @ tree.S[i]
        if i > 0:
            Ui, Di = U[..., i, :], D[..., i, None]
            ia = art_inertia[..., i, :, :] - Ui[..., :, None] * Ui[..., None, :] / Di[..., None]
            pa = (art_bias[..., i, :] + _mv(ia, bias_acc[..., i, :])
                  + Ui * (u[..., i, None] / Di))
            x = xup[..., i, :, :]
            art_inertia[..., i - 1, :, :] += np.swapaxes(x, -1, -2) @ ia @ x
            art_bias[..., i - 1, :] += _mtv(x, pa)
    qdd = np.zeros(v.shape)
    acc = None
    for i in range(nv):
        acc = bias_acc[..., i, :] if i == 0 else _mv(xup[..., i, :, :], acc) + bias_acc[..., i, :]
        qdd[..., i] = (u[..., i] - np.einsum('...j,...j->...', U[..., i, :], acc)) / D[..., i]
        acc = acc + tree.S[i] * qdd[..., i, None]
    return qdd


def forward_dynamics(model, q, v, tau, f_ext=None) -> np.ndarray:
    """Forward dynamics by ``M(q) a = tau - rnea(q, v, 0, f_ext)`` (crba + RNEA bias)."""
    bias = rnea(model, q, v, np.zeros_like(np.asarray(v, dtype=float)), f_ext)
    rhs = np.asarray(tau, dtype=float) - bias
    mass = crba(model, q)
    if rhs.ndim == 1:
        return np.linalg.solve(mass, rhs)
    return np.linalg.solve(mass, rhs[..., None])[..., 0]


def friction_body_forces(model, friction, body_vel) -> tuple[np.ndarray, np.ndarray]:
    """Ground friction on every body as ``f_ext`` (..., nv, 3) in body frames, and its power (W).

    body_vel: body spatial velocities from :func:`body_velocities`. The massless
    base bodies get no friction. A link's CM is at (L/2, 0) in its frame.
    """
    half = model.link_length / 2.0
    link_vel = body_vel[..., 2:, :]
    omega = link_vel[..., 0]
    f_t, f_n, tau, power = friction.link_forces(model, link_vel[..., 1],
                                                link_vel[..., 2] + omega * half, omega)
    out = np.zeros(body_vel.shape)
    out[..., 2:, 0] = tau + half * f_n
    out[..., 2:, 1] = f_t
    out[..., 2:, 2] = f_n
    return out, power.sum(axis=-1)
