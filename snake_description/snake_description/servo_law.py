"""The joint servo law, one for the simulator and the module emulator (NumPy only).

    tau = clip(kp (q_ref - q) + kd (dq_ref - dq), lower(dq), upper(dq))

The description gives the PD gains (``servo.kp``, ``servo.kd``), a continuous
torque limit and a no-load speed (``joints.torque_limit``, ``joints.velocity_limit``).
A geared DC servo can drive at most ``torque_limit * (1 - |dq|/velocity_limit)`` in
the direction it is already turning (zero at the no-load speed), and can always
brake with the full ``torque_limit``: the torque-speed envelope, our reading of
"no-load speed". snake_sim's servo mode (``snake_sim.core.servo.ServoModel``, which
adds the joint's stops and rotor inertia) and the emulator's servo bank
(``snake_hw_bridge.core.servo_model``) both apply it. Units: rad, rad/s, N*m.
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class ServoLaw:
    kp: float              # N*m/rad
    kd: float              # N*m*s/rad
    torque_limit: float    # N*m
    velocity_limit: float  # rad/s, no-load speed

    @classmethod
    def from_description(cls, description) -> ServoLaw:
        gains, limits = description.servo, description.limits
        return cls(kp=gains.kp, kd=gains.kd, torque_limit=limits.torque,
                   velocity_limit=limits.velocity)

    def torque_bounds(self, dq):
        """(lower, upper) N*m available at joint speed dq (rad/s)."""
        ratio = dq / self.velocity_limit
        upper = self.torque_limit * np.clip(1.0 - ratio, 0.0, 1.0)
        lower = -self.torque_limit * np.clip(1.0 + ratio, 0.0, 1.0)
        return lower, upper

    def bound_lines(self, dq):
        """The envelope's bounds as lines in the joint speed around dq:
        ``upper = u0 + u1 * dq``, ``lower = l0 + l1 * dq`` (N*m, N*m*s/rad), for implicit steps."""
        ratio = dq / self.velocity_limit
        slope = self.torque_limit / self.velocity_limit
        below, above = ratio < 1.0, ratio > -1.0
        u0 = self.torque_limit * below
        l0 = -self.torque_limit * above
        return u0, -slope * (below & (ratio > 0.0)), l0, -slope * (above & (ratio < 0.0))

    def clamp(self, pd_torque, dq):
        """A PD torque (N*m) clamped to the envelope at joint speed dq (rad/s)."""
        lower, upper = self.torque_bounds(dq)
        return np.clip(pd_torque, lower, upper)

    def torque(self, q, dq, q_ref, dq_ref):
        """The servo's output torque (N*m) at joint state (q, dq) tracking (q_ref, dq_ref)."""
        return self.clamp(self.kp * (q_ref - q) + self.kd * (dq_ref - dq), dq)
