"""Hirose's serpenoid joint reference (the paper's Eq. 1-2), ROS-free.

    phi_i(t) = 2*alpha*sin(omega*t + (i-1)*beta) + gamma,   i = 1 .. n-1

Joint 1 is at the tail (indices start at 1 as in the paper; arrays here start
at 0, so array index k is joint k+1). With beta > 0 and omega > 0 joint i+1
reaches a given phase beta/omega seconds before joint i: the body wave travels
from the head towards the tail, and on anisotropic ground (C_N > C_T) that
pushes the snake towards its head (+x of the body, REP-103 forward).
Units: alpha, beta, gamma in rad; omega in rad/s; t in s.

Derivative contract: :func:`serpenoid_at_phase` returns q and its exact first
and second time derivatives given the shape's own derivatives (alpha', alpha'',
gamma', gamma'', each joint's phase rate and its derivative), so a gait whose
parameters slew (see :mod:`snake_gait.core.ramps`) publishes dq = d(q)/dt and
ddq = d(dq)/dt; with fixed parameters it is the closed form of Eq. 1.
"""
from __future__ import annotations

import math

import numpy as np

from snake_description.serpenoid_params import SerpenoidParams

# The paper's efficient gait (Section 3, n = 8, C_T/C_N = 0.1). The text does not
# say whether 0.7 rad is alpha inside 2*alpha*sin or the joint amplitude; we take
# it literally as alpha in Eq. 1 (joint amplitude 1.4 rad). See docs/paper-errata.md.
PAPER_EFFICIENT_GAIT = SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=3.0)
# The paper's Fig. 3 circular gait: gamma given as 1.2 degrees.
PAPER_FIG3_GAIT = SerpenoidParams(alpha=0.5, beta=1.1, gamma=math.radians(1.2), omega=2.5)


def joint_phase_offsets(n_joints: int, beta: float) -> np.ndarray:
    """rad, (i-1)*beta for joints i = 1..n_joints, shape (n_joints,)."""
    return np.arange(n_joints) * beta


def serpenoid(t, params: SerpenoidParams, n_joints: int):
    """Joint angles, velocities and accelerations of a fixed serpenoid at time t.

    t: s, scalar or array of shape (T,). Returns (q, dq, ddq) in rad, rad/s,
    rad/s^2, each of shape (n_joints,) for scalar t or (T, n_joints).
    """
    t = np.asarray(t, dtype=float)
    phase = params.omega * t[..., None] + joint_phase_offsets(n_joints, params.beta)
    return serpenoid_at_phase(phase, params.alpha, params.gamma, params.omega)


def serpenoid_at_phase(phase, alpha, gamma, omega, alpha_rate=0.0, gamma_rate=0.0, *,
                       alpha_accel=0.0, gamma_accel=0.0, omega_rate=0.0):
    """(q, dq, ddq) of q = 2*alpha*sin(phase) + gamma and its exact time derivatives.

    phase: rad, each joint's phase, shape (..., n_joints). Every other argument
    is a scalar or an array broadcastable to ``phase``:
    alpha, gamma: rad, the shape now; alpha_rate, gamma_rate: rad/s, their time
    derivatives; alpha_accel, gamma_accel: rad/s^2, their second derivatives;
    omega: rad/s, d(phase)/dt of each joint; omega_rate: rad/s^2, d(omega)/dt.

    While beta slews, joint i's phase is phase_1 + (i-1)*beta, so its omega is
    omega + (i-1)*d(beta)/dt and its omega_rate d(omega)/dt + (i-1)*d2(beta)/dt2:
    pass them per joint (see :class:`snake_gait.core.GaitGenerator`). With the
    arguments the derivatives of each other, dq is exactly d(q)/dt and ddq
    exactly d(dq)/dt:

        dq  = 2*alpha'*sin + 2*alpha*omega*cos + gamma'
        ddq = 2*alpha''*sin + 4*alpha'*omega*cos + 2*alpha*(omega'*cos - omega^2*sin) + gamma''

    The defaults (all rates 0) give the fixed serpenoid of Eq. 1.
    """
    s, c = np.sin(phase), np.cos(phase)
    q = 2.0 * alpha * s + gamma
    dq = 2.0 * alpha * omega * c + 2.0 * alpha_rate * s + gamma_rate
    ddq = (2.0 * alpha_accel * s + 4.0 * alpha_rate * omega * c
           + 2.0 * alpha * (omega_rate * c - omega * omega * s) + gamma_accel)
    return q, dq, ddq
