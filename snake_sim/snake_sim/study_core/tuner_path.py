"""The gait tuner's run over the model's power map (``study tuner-path``; ROS-free).

The tuner (``ros2 run snake_gait gait_tuner``) publishes every trial on
``/gait_tuner/history`` (``snake_description.interface``: a latched
Float64MultiArray, one row of ``TUNER_TRIAL_LAYOUT`` per trial), which ``record``
records by default (read back by :mod:`snake_energy.bags.tuner_history`). Here: the
power the model needs at the target speed over the tuner's (alpha, beta) trust region, the
map the offline optimiser (:func:`optimize.optimize_gait`) searches, so one
picture shows where the measured run went on the model's landscape.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from .cases import RolloutCase
from .optimize import required_power


@dataclasses.dataclass(frozen=True)
class PowerMap:
    """W the model needs at ``speed`` (m/s) on the grid ``alphas`` x ``betas`` (rad);
    ``power[i, j]`` at (alphas[i], betas[j]); inf where the shape does not move forward.
    Computed at one ``omega`` (rad/s) and scaled to the speed (rate independence)."""
    alphas: np.ndarray
    betas: np.ndarray
    power: np.ndarray
    speed: float
    omega: float

    @functools.cached_property
    def _interpolate(self) -> RegularGridInterpolator:
        return RegularGridInterpolator((self.alphas, self.betas), self.power,
                                       bounds_error=False, fill_value=np.nan)

    def at(self, alpha: float, beta: float) -> float:
        """W at (alpha, beta), linear between grid points (NaN outside the grid)."""
        return float(self._interpolate([[alpha, beta]])[0])

    @property
    def least(self) -> tuple[float, float, float]:
        """(alpha rad, beta rad, W) of the least power on the grid."""
        i, j = np.unravel_index(int(np.argmin(self.power)), self.power.shape)
        return float(self.alphas[i]), float(self.betas[j]), float(self.power[i, j])


def power_map(evaluate, case: RolloutCase, speed: float, alphas, betas, omega: float,
              desc: str = 'tuner-path map') -> PowerMap:
    """The model's power at ``speed`` over ``alphas`` x ``betas`` (one batch of rollouts at
    ``omega``, each scaled to the speed as the optimiser's grid is: ``required_power``)."""
    alphas, betas = np.asarray(alphas, float), np.asarray(betas, float)
    cases = [case.with_gait(alpha=float(a), beta=float(b), gamma=0.0, omega=float(omega))
             for a in alphas for b in betas]
    figures = evaluate(cases, desc=desc)
    power = np.array([required_power(f, speed) for f in figures]).reshape(len(alphas), len(betas))
    return PowerMap(alphas, betas, power, float(speed), float(omega))
