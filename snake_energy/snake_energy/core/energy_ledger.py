"""Running integrals of the simulator's ground-truth power, for diagnostics and bags.

ROS-free. The sim node adds each published state (trapezoid rule at the
publish rate, 100 Hz by default: the power's fastest content is at twice the
gait frequency, ~6 rad/s, so the rule's relative error is ~(h*6)^2/12 ~ 3e-4).
Publishing cumulative integrals rather than averages lets any consumer (the
bag report) get means over any window from two samples, exact at the samples:
``mean P_L over [a, b] = (E_L(b) - E_L(a)) / (b - a)``.
"""
from __future__ import annotations

import numpy as np


class EnergyLedger:
    """Cumulative since the first sample (SI): J, J, J*s."""

    def __init__(self):
        self.input_energy = 0.0             # J, integral of P_in = sum tau_i dphi_i
        self.dissipated_energy = 0.0        # J, integral of P_L (friction, >= 0)
        self.kinetic_energy_integral = 0.0  # J*s, integral of K_E
        self.kinetic_energy = 0.0           # J, latest K_E
        self._initial_kinetic_energy = 0.0  # J
        self._last: tuple | None = None     # (t, P_in, P_L, K_E)

    def add(self, t: float, power_in: float, power_loss: float, kinetic_energy: float) -> None:
        """One sample: t s, P_in W, P_L W, K_E J. A sample at or before the last restarts."""
        sample = (float(t), float(power_in), float(power_loss), float(kinetic_energy))
        last = self._last
        if last is not None and sample[0] > last[0]:
            h = sample[0] - last[0]
            self.input_energy += 0.5 * h * (last[1] + sample[1])
            self.dissipated_energy += 0.5 * h * (last[2] + sample[2])
            self.kinetic_energy_integral += 0.5 * h * (last[3] + sample[3])
        else:
            self.input_energy = self.dissipated_energy = self.kinetic_energy_integral = 0.0
            self._initial_kinetic_energy = sample[3]
        self.kinetic_energy = sample[3]
        self._last = sample

    @property
    def balance_residual(self) -> float:
        """J, integral(P_in) - integral(P_L) - (K_E now - K_E at the first sample)."""
        return (self.input_energy - self.dissipated_energy
                - (self.kinetic_energy - self._initial_kinetic_energy))


def window_means(samples, start_s: float, end_s: float):
    """(mean P_in W, mean P_L W, mean K_E J) over [start_s, end_s] from ledger samples.

    samples: rows (t s, input_energy J, dissipated_energy J, kinetic_energy_integral J*s)
    in time order, e.g. the sim's /diagnostics; the integrals are interpolated
    linearly at the window ends. A window the samples do not cover is cut to
    the part they cover (a sample every 0.2 s leaves at most that much out);
    None if nothing of it is covered.
    """
    rows = np.asarray(samples, dtype=float).reshape(-1, 4)
    if len(rows) < 2:
        return None
    start_s, end_s = max(start_s, rows[0, 0]), min(end_s, rows[-1, 0])
    if not end_s > start_s:
        return None
    at = np.array([[np.interp(t, rows[:, 0], rows[:, k]) for k in (1, 2, 3)]
                   for t in (start_s, end_s)])
    return tuple(float(v) for v in (at[1] - at[0]) / (end_s - start_s))
