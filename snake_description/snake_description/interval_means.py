"""What /joint_states' velocity and effort mean: averages over the interval since the
previous sample (ROS-free).

The modules' FEEDBACK reports each joint's velocity and torque averaged over the
interval since the previous SYNC (the DBC says so; a drive's encoder-difference
velocity and averaged current are such means), the position at the SYNC; the
simulator publishes its /joint_states the same way. The energy figures take the work
of an interval as its mean effort times the displacement between its end positions
(``snake_energy.core.figures.interval_work``).

Why means: within a control cycle the servo torque swings with the age of the
reference (a late SYNC's frozen reference, the jump when the next setpoint lands),
and the state at each SYNC is one phase of that swing. Through the CAN bridge the
energy monitor measured 0.126 W from sampled tau*dq where the hardware-in-the-loop
body took 0.32 W; with interval means, one message per SYNC and the displacement
rule, within 0.6 % of the body (``snake_hw_bridge/test/test_bridge_hil_node.py``,
``benchmarks/probe_hil_power.py``).
"""
from __future__ import annotations

import numpy as np


class IntervalMeans:
    """Running means of ``n`` joints' velocity (rad/s) and effort (N*m) over the steps
    added since the last :meth:`take`; ``work_j`` (J, sum over the steps of h * effort .
    velocity) and ``time_s`` (s) over every step ever added: the body's own account of
    its input work, the ground truth a power measurement is checked against."""

    def __init__(self, n: int):
        self.work_j = 0.0
        self.time_s = 0.0
        self._duration_s = 0.0
        self._velocity = np.zeros(n)     # rad, integral of the velocity
        self._effort = np.zeros(n)       # N*m*s, integral of the effort
        self._last = (np.zeros(n), np.zeros(n))

    def add(self, h: float, velocity, effort) -> None:
        """One integration step of ``h`` s that ended at ``velocity`` and ``effort``."""
        velocity, effort = np.asarray(velocity, dtype=float), np.asarray(effort, dtype=float)
        self.work_j += h * float(np.dot(effort, velocity))
        self.time_s += h
        self._duration_s += h
        self._velocity += h * velocity
        self._effort += h * effort

    def take_at(self, offset_s: float, velocity, effort) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`take` for an interval that ends ``offset_s`` (s) after the end of the last
        step added (negative: before it), the joints there at ``velocity`` and ``effort``:
        that stretch is counted in this interval and taken out of the next, whose first
        step covers it (a SYNC that falls between two physics steps). The work account
        (``work_j``, ``time_s``) is the steps' own."""
        self._stretch(offset_s, velocity, effort)
        means = self.take()
        self._stretch(-offset_s, velocity, effort)
        return means

    def _stretch(self, h: float, velocity, effort) -> None:
        self._duration_s += h
        self._velocity += h * np.asarray(velocity, dtype=float)
        self._effort += h * np.asarray(effort, dtype=float)

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """(rad/s, N*m) means since the previous call, which starts a new interval; the
        previous means again if nothing was added since."""
        if self._duration_s > 0:
            self._last = (self._velocity / self._duration_s, self._effort / self._duration_s)
            self._duration_s = 0.0
            self._velocity = np.zeros_like(self._velocity)
            self._effort = np.zeros_like(self._effort)
        return self._last[0].copy(), self._last[1].copy()
