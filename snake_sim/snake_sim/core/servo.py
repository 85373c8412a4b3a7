"""The simulator's joint: the servo law (snake_description.servo_law: the PD law with a
torque limit and a torque-speed envelope, the emulator's too), the rotor inertia it
reflects, and the joint's mechanical stops.

The joint it drives has mechanical stops at +-``stop_angle`` (the description's
``joints.position_limit``): past one, a spring-damper (Kelvin-Voigt contact,
``-stop_stiffness (q - edge) - stop_damping dq``) pushes the joint back, whatever the
servo does. Not part of the servo's output torque (it is the housing's), so the input
power ``tau . dq`` does not include it; its spring's energy and its damper's loss are
the stop's. With the default ``stop_angle`` of inf there is no stop. Units: rad,
rad/s, N*m.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_description.servo_law import ServoLaw


@dataclasses.dataclass(frozen=True)
class ServoModel(ServoLaw):
    """kp, kd, torque_limit, velocity_limit: the :class:`ServoLaw`'s; then the joint's."""
    rotor_inertia: float = 0.0     # kg*m^2 reflected at the joint
    stop_angle: float = math.inf   # rad, |q| where the mechanical stops begin
    stop_stiffness: float = 0.0    # N*m/rad, past a stop
    stop_damping: float = 0.0      # N*m*s/rad, past a stop

    @classmethod
    def from_description(cls, description) -> ServoModel:
        law, stop = ServoLaw.from_description(description), description.stop
        return cls(**dataclasses.asdict(law), rotor_inertia=description.servo.rotor_inertia,
                   stop_angle=description.limits.position, stop_stiffness=stop.stiffness,
                   stop_damping=stop.damping)

    def stop_torque(self, q, dq):
        """The mechanical stops' torque (N*m) at joint state (q rad, dq rad/s): zero inside."""
        past = q - np.clip(q, -self.stop_angle, self.stop_angle)
        return np.where(past != 0.0, -self.stop_stiffness * past - self.stop_damping * dq, 0.0)

    def stop_lines(self, q, dq, dt):
        """The stops' torque at the middle of a step of ``dt`` (s) from joint state (q, dq),
        affine in the step's end speed dq_new: ``(a, b)`` with ``tau = a + b dq_new`` (N*m,
        N*m*s/rad), zero for joints that the start speed does not carry past a stop by
        mid-step. The mid-step state is ``q + dt/4 (dq + dq_new)``, ``(dq + dq_new)/2``, as for
        the PD law (:mod:`.integrators`); implicit in dq_new, so any stiffness is stable."""
        mid = q + 0.5 * dt * dq
        past = mid - np.clip(mid, -self.stop_angle, self.stop_angle)
        touching = past != 0.0
        a = -self.stop_stiffness * (past - 0.25 * dt * dq) - 0.5 * self.stop_damping * dq
        b = -(0.25 * dt * self.stop_stiffness + 0.5 * self.stop_damping)
        return np.where(touching, a, 0.0), np.where(touching, b, 0.0)

    def stop_free(self, q, dq, dt) -> bool:
        """True when no joint's start speed carries it past a stop within half a step."""
        return bool(np.abs(q + 0.5 * dt * dq).max(initial=0.0) < self.stop_angle)
