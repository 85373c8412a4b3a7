"""Fixed-step integrator of the servo mode (real-time sim node, batched studies).

``servo_step``: one step of the chain in absolute coordinates (see :mod:`.model`).
Semi-implicit (symplectic) Euler: the new velocity from the dynamics at the old
state, the new position from the new velocity; first order in dt. The servo
torques are implicit (linear in the new joint speeds, solved together with the
dynamics): the PD gains against a light link (~4e-4 kg*m^2) and the slope of the
torque-speed envelope are stiff (eigenvalues down to ~ -5e3 1/s), so an explicit
step at 1 kHz would be unstable or chatter. Friction and Coriolis terms are explicit
(their rates, ~C_N and ~mu*g/v_reg, are far below 1/dt).
"""
from __future__ import annotations

import numpy as np

from . import chain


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
    # Every joint torque is made affine in the new joint speed, tau = a + b * dphi_new:
    # the PD law with q_new = q + dt * dphi_new, or the envelope bound it is clamped to
    # (its slope is a damping of ~tau_limit/velocity_limit, as stiff as kd). Which one
    # applies is found by an active-set pass: start from the explicit torque, re-solve
    # while the new speeds put a joint on another piece.
    pd_a, pd_b = servo.kp * (q_ref - phi) + servo.kd * dq_ref, -(servo.kd + dt * servo.kp)
    u0, u1, l0, l1 = servo.bound_lines(dphi)
    piece = _servo_piece(pd_a + pd_b * dphi, u0 + u1 * dphi, l0 + l1 * dphi)
    for _ in range(3):
        at_upper, at_lower = piece > 0, piece < 0
        a = np.where(at_upper, u0, np.where(at_lower, l0, pd_a))
        b = np.where(at_upper, u1, np.where(at_lower, l1, pd_b))
        matrix = mass.copy()
        matrix[..., 2:, 2:] -= dt * (joint_map * b[..., None, :]) @ joint_map.T
        rhs = momentum.copy()
        rhs[..., 2:] += dt * (a @ joint_map.T)
        zd_new = _solve(matrix, rhs)
        dphi_new = zd_new[..., 3:] - zd_new[..., 2:-1]
        tau = a + b * dphi_new
        new_piece = _servo_piece(pd_a + pd_b * dphi_new, u0 + u1 * dphi_new, l0 + l1 * dphi_new)
        if np.array_equal(new_piece, piece):
            break
        piece = new_piece
    return z + dt * zd_new, zd_new, tau


def servo_acceleration(model, friction, servo, z, zd, q_ref, dq_ref):
    """(zdd, tau, friction_power): the continuous servo-mode dynamics (explicit servo law), for scipy."""
    mass, force, friction_power = _terms(model, friction, servo, z, zd)
    tau = servo.torque(np.diff(z[..., 2:], axis=-1), np.diff(zd[..., 2:], axis=-1), q_ref, dq_ref)
    force[..., 2:] += tau @ model.joint_map.T
    return _solve(mass, force), tau, friction_power
