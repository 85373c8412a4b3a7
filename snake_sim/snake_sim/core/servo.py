"""The joint servo model: a PD law with a torque limit and a torque-speed envelope.

    tau = clip(kp (q_ref - q) + kd (dq_ref - dq), lower(dq), upper(dq))

The description gives a continuous torque limit and a no-load speed. A geared
DC servo can drive at most ``torque_limit * (1 - |dq|/velocity_limit)`` in the
direction it is already turning (zero at the no-load speed), and can always
brake with the full ``torque_limit``. Units: rad, rad/s, N*m.
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class ServoModel:
    kp: float              # N*m/rad
    kd: float              # N*m*s/rad
    torque_limit: float    # N*m
    velocity_limit: float  # rad/s, no-load speed
    rotor_inertia: float = 0.0  # kg*m^2 reflected at the joint

    @classmethod
    def from_description(cls, description) -> ServoModel:
        gains, limits = description.servo, description.limits
        return cls(kp=gains.kp, kd=gains.kd, torque_limit=limits.torque,
                   velocity_limit=limits.velocity, rotor_inertia=gains.rotor_inertia)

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

    def torque(self, q, dq, q_ref, dq_ref):
        """The servo's output torque (N*m) at joint state (q, dq) tracking (q_ref, dq_ref)."""
        lower, upper = self.torque_bounds(dq)
        return np.clip(self.kp * (q_ref - q) + self.kd * (dq_ref - dq), lower, upper)
