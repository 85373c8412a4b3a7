"""Velocity command (forward speed, turn rate) -> serpenoid omega and gamma.

The linear calibration of ``gait_mode: manual`` (``gait_mode: efficient`` takes
alpha and beta from the energy study's gait map instead, :mod:`.gait_map`):
    speed = speed_per_omega * omega                   (m/s; speed ~ omega, paper Fig. 4)
    yaw_rate = yaw_rate_per_gamma * omega * gamma     (rad/s)
The constants live in the description YAML (``gait:``), measured in the simulator
(net speed over whole periods; snake_sim/test/test_calibration.py re-measures
them). Negative speed reverses
the wave (omega < 0). ROS-free.
"""
from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class LinearSteering:
    speed_per_omega: float     # m/s per rad/s
    yaw_rate_per_gamma: float  # (rad/s) per (rad/s * rad)
    max_omega: float           # rad/s
    max_gamma: float           # rad

    def command(self, speed: float, yaw_rate: float) -> tuple[float, float, bool]:
        """(omega rad/s, gamma rad, saturated) for a forward speed (m/s) and yaw rate (rad/s)."""
        if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
            raise ValueError(f'non-finite velocity command: speed={speed}, yaw_rate={yaw_rate}')
        omega = speed / self.speed_per_omega
        saturated = abs(omega) > self.max_omega
        omega = max(-self.max_omega, min(self.max_omega, omega))
        gamma, gamma_saturated = self.gamma_for(yaw_rate, omega)
        return omega, gamma, saturated or gamma_saturated

    def gamma_for(self, yaw_rate: float, omega: float) -> tuple[float, bool]:
        """(gamma rad, saturated) turning at yaw_rate (rad/s) with the wave at omega (rad/s):
        the one yaw formula of both gait modes; no turn without a wave (saturated then)."""
        if omega == 0.0:
            return 0.0, yaw_rate != 0.0
        gamma = yaw_rate / (self.yaw_rate_per_gamma * omega)
        if abs(gamma) > self.max_gamma:
            return math.copysign(self.max_gamma, gamma), True
        return gamma, False
