"""Live tracking error: measured joint angles against the gait's reference trajectory.

NumPy and SciPy only. The energy monitor feeds :class:`TrackingWindow` the
trajectory messages it hears (``JointTrajectory``: a start time, points at
``time_from_start``) and the measured joint angles, on one clock (message
stamps, s), and asks for the error over the energy figures' averaging window.

The reference is followed as the simulator's trajectory buffer, a trajectory
controller and the bag report (``snake_energy.bags.series.TrajectoryReference``)
do, by the one rule of :mod:`snake_description.trajectory_sampling`: each
message replaces the points before it from its first point on; cubic Hermite
between points with velocities, else linear. The error is the RMS of
``q - q_ref`` over joints and time (time integral of the per-sample mean
square by the trapezoid rule over the joint states in the window), the
amplitude the median over joints of half the reference's peak-to-peak swing
in the window (``2*alpha`` for the serpenoid, Eq. 1), so the percentage needs
no gait parameters.
"""
from __future__ import annotations

import collections
import math

import numpy as np

from snake_description import trajectory_sampling

from .figures import window_mean

NAN = math.nan


class TrackingWindow:
    """window_s: s of history kept (the energy monitor's window)."""

    def __init__(self, window_s: float):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f'window_s must be a positive finite number, got {window_s!r}')
        self.window_s = float(window_s)
        self._references: collections.deque = collections.deque()  # (start s, t, q, dq)
        self._measured: collections.deque = collections.deque()    # (t s, q (n,))

    def reset(self) -> None:
        self._references.clear()
        self._measured.clear()

    def push_reference(self, start_s: float, times_s, positions, velocities=None) -> None:
        """One trajectory: start s, point times s after it (P,), positions rad (P, n),
        velocities rad/s (P, n), NaN rows or None where the points have none."""
        times = np.asarray(times_s, dtype=float).reshape(-1)
        q = np.asarray(positions, dtype=float).reshape(len(times), -1)
        if len(times) == 0 or not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
            return
        dq = None if velocities is None else np.asarray(velocities, dtype=float).reshape(q.shape)
        start = float(start_s)
        if self._references and start < self._references[-1][0]:
            self._references.clear()     # the sender's clock went back (a restart)
        self._references.append((start, start + times, q, dq))
        while len(self._references) > 1 and \
                self._references[1][0] <= self._newest() - self.window_s - 1.0:
            self._references.popleft()

    def push_joint_state(self, t: float, q) -> None:
        """One measured sample: t s, joint angles rad (n,), in the reference's order."""
        if self._measured and t <= self._measured[-1][0]:
            if t < self._measured[-1][0]:
                self.reset()             # the joint states restarted
            else:
                return
        self._measured.append((float(t), np.asarray(q, dtype=float)))
        while len(self._measured) > 2 and self._measured[1][0] <= t - self.window_s:
            self._measured.popleft()

    def _newest(self) -> float:
        return self._measured[-1][0] if self._measured else self._references[-1][0]

    def reference_at(self, t) -> np.ndarray:
        """rad (T, n) at times t (T,); NaN where no trajectory covers t."""
        t = np.asarray(t, dtype=float).reshape(-1)
        knots_t, knots_q, knots_dq = trajectory_sampling.followed_points(
            [(times, q, dq) for _, times, q, dq in self._references])
        if len(knots_t) == 0:
            width = self._references[-1][2].shape[1] if self._references else 0
            return np.full((len(t), width), NAN)
        return trajectory_sampling.sample_followed(knots_t, knots_q, knots_dq, t)

    def error(self, start_s: float, end_s: float) -> tuple[float, float]:
        """(RMS error rad, amplitude rad) over [start_s, end_s]; NaN where it cannot be had
        (no reference over the whole window, fewer than two samples in it)."""
        if not (end_s > start_s) or len(self._measured) < 2 or not self._references:
            return NAN, NAN
        t = np.array([s[0] for s in self._measured])
        inside = (t >= start_s) & (t <= end_s)
        if inside.sum() < 2:
            return NAN, NAN
        t, q = t[inside], np.array([s[1] for s in self._measured])[inside]
        q_ref = self.reference_at(t)
        if q_ref.shape != q.shape or not np.all(np.isfinite(q_ref)):
            return NAN, NAN
        squared = np.mean((q - q_ref) ** 2, axis=1)
        rms = math.sqrt(max(float(window_mean(t, squared, t[0], t[-1])), 0.0))
        amplitude = float(np.median(np.ptp(q_ref, axis=0))) / 2.0
        return rms, amplitude if amplitude > 0 else NAN


def tracking_percent(rms: float, amplitude: float) -> float:
    """%, RMS error in per cent of the joint amplitude (NaN without one)."""
    if not (math.isfinite(rms) and math.isfinite(amplitude) and amplitude > 0):
        return NAN
    return 100.0 * rms / amplitude
