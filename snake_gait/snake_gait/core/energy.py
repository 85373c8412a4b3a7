"""Mechanical energy figures from joint states (and odometry when there is one).

ROS-free (NumPy only). The same functions serve the live energy monitor
(``energy_monitor`` node, sim or hardware), the bag report and the tests, so a
figure means the same thing everywhere.

Signals, all SI: ``t`` s, joint velocities ``dq`` rad/s and efforts ``tau``
N*m with shape (T, n_joints) (joint 1 = tail, array index 0); COM position m
in the odom frame; heading rad (REP-103, CCW positive).

Averaging window (:func:`averaging_window`):
  * with a gait period P: skip ``skip_periods`` periods from the first sample
    (the start-up transient; 2 by default, as the dynamics core does), then
    average over the largest whole number of periods that fits. If none fits
    after the skip, the figures cover what is left after the skip (or the whole
    record if nothing is left) and ``periods_averaged`` is 0, which marks them
    as not a whole-period average;
  * without a period: the whole record, ``periods_averaged`` = 0.
Means are exact integrals of the piecewise-linear interpolant of the samples
over the window (trapezoid rule with the window ends interpolated), divided by
the window length; positive and negative work clip the interpolated power at
the samples, so a zero crossing between two samples costs at most one sample
interval's worth of error.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from typing import Sequence

import numpy as np

# scipy's trapezoid, not np.trapezoid: NumPy 1.26 (Ubuntu 24.04, the Docker
# image) has only np.trapz, and scipy.integrate.trapezoid exists in both.
from scipy.integrate import trapezoid

STANDARD_GRAVITY = 9.80665  # m/s^2
NAN = math.nan


@dataclasses.dataclass(frozen=True)
class EnergyFigures:
    """Energy and locomotion figures over one averaging window (SI units).

    Fields that need an input that was not given are NaN (see each field).
    """
    duration_s: float              # s, length of the averaging window
    periods_averaged: int          # whole gait periods in the window (0: not period-aligned)
    power_in: float                # W, mean of P_in = sum_i tau_i * dphi_i
    power_in_peak: float           # W, max of P_in over the window samples
    work_positive: float           # J, integral of max(P_in, 0)
    work_negative: float           # J, integral of min(P_in, 0) (<= 0, regenerative)
    power_per_joint: tuple         # W, mean of tau_i * dphi_i per joint, tail to head
    speed: float                   # m/s, COM speed along its path (NaN without odometry)
    heading_rate: float            # rad/s, CCW positive (NaN without odometry)
    cost_of_transport: float       # 1, P_in / (m_total g v) (NaN without mass or speed)
    tow_efficiency: float          # 1, C_T m_total v^2 / P_in (NaN unless c_t given)
    tracking_error_rms: float      # rad, RMS of q - q_ref over joints and time
    tracking_error_percent: float  # %, tracking_error_rms / joint amplitude (2*alpha)
    period_s: float = NAN          # s, gait period used (given or detected; NaN if none)
    window_start_s: float = NAN    # s, time of the window start (same clock as t)

    @property
    def window_end_s(self) -> float:
        return self.window_start_s + self.duration_s

    def as_dict(self) -> dict:
        """Plain dict (JSON-ready: tuples become lists, NaN stays float NaN)."""
        values = dataclasses.asdict(self)
        values['power_per_joint'] = list(self.power_per_joint)
        return values

    @classmethod
    def empty(cls, n_joints: int) -> EnergyFigures:
        """Figures of a record too short to average (all NaN, zero duration)."""
        return cls(duration_s=0.0, periods_averaged=0, power_in=NAN, power_in_peak=NAN,
                   work_positive=NAN, work_negative=NAN, power_per_joint=(NAN,) * n_joints,
                   speed=NAN, heading_rate=NAN, cost_of_transport=NAN, tow_efficiency=NAN,
                   tracking_error_rms=NAN, tracking_error_percent=NAN)


def averaging_window(t_first: float, t_last: float, period_s: float | None = None,
                     skip_periods: int = 2) -> tuple[float, float, int]:
    """(start s, end s, whole periods) of the window, by the rule in the module doc."""
    if not t_last >= t_first:
        raise ValueError(f'window end {t_last} before its start {t_first}')
    if period_s is None or not math.isfinite(period_s):
        return t_first, t_last, 0
    if not period_s > 0:
        raise ValueError(f'period_s must be > 0, got {period_s}')
    if isinstance(skip_periods, bool) or not isinstance(skip_periods, int) or skip_periods < 0:
        raise ValueError(f'skip_periods must be an integer >= 0, got {skip_periods!r}')
    start = t_first + skip_periods * period_s
    if start >= t_last:
        return t_first, t_last, 0
    # The small slack keeps a record of exactly k periods from rounding to k - 1.
    periods = int(math.floor((t_last - start) / period_s + 1e-9))
    if periods < 1:
        return start, t_last, 0
    return start, min(start + periods * period_s, t_last), periods


def window_integral(t: np.ndarray, y: np.ndarray, start: float, end: float) -> np.ndarray:
    """Integral over [start, end] of the piecewise-linear interpolant of y(t).

    t: (T,) increasing; y: (T,) or (T, k). Returns a scalar or (k,) array.
    """
    grid, values = _window_samples(t, y, start, end)
    return trapezoid(values, grid, axis=0)


def _window_samples(t, y, start, end):
    """The samples inside (start, end) with the interpolated end points added."""
    inside = (t > start) & (t < end)
    grid = np.concatenate(([start], t[inside], [end]))
    y2 = y.reshape(len(t), -1)
    values = np.column_stack([np.interp(grid, t, column) for column in y2.T])
    return grid, values.reshape((len(grid),) + y.shape[1:])


def detect_period(t, q, *, min_amplitude: float = 0.02) -> float | None:
    """s, the gait period seen in joint angles q (T, n) at times t (T,), or None.

    Per joint: rising crossings of the de-meaned angle through zero, counted
    only when the angle goes from below -h to above +h (h a quarter of the
    half swing, so noise near zero does not count twice) and timed by linear
    interpolation at the last zero crossing before +h. Zero crossings, unlike
    peaks, are steep, so noise shifts them little, and a start-up amplitude
    ramp does not move them at all. The joint's period is
    (last - first) / (count - 1); the result is the median over the joints that
    swing more than ``2*min_amplitude`` rad with at least two crossings.
    Hand-written: scipy.signal has peak finding but no hysteresis crossings.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float).reshape(len(t), -1)
    periods = []
    for column in q.T:
        swing = float(np.ptp(column)) if len(column) else 0.0
        if swing < 2.0 * min_amplitude:
            continue
        times = _rising_crossings(t, column - column.mean(), 0.125 * swing)
        if len(times) >= 2:
            periods.append((times[-1] - times[0]) / (len(times) - 1))
    return float(np.median(periods)) if periods else None


def _rising_crossings(t: np.ndarray, x: np.ndarray, hysteresis: float) -> np.ndarray:
    """s, times where x rises through 0 on its way from -hysteresis to +hysteresis."""
    band = np.where(x > hysteresis, 1, np.where(x < -hysteresis, -1, 0))
    known = np.flatnonzero(band)
    if len(known) < 2:
        return np.empty(0)
    # carry the last band left through the dead zone, then find -1 -> +1 steps
    held = band[known]
    entries = known[1:][(held[:-1] == -1) & (held[1:] == 1)]
    zero_up = np.flatnonzero((x[:-1] <= 0.0) & (x[1:] > 0.0))
    j = zero_up[np.searchsorted(zero_up, entries) - 1]   # last zero crossing before entry
    return t[j] + (t[j + 1] - t[j]) * (-x[j]) / (x[j + 1] - x[j])


def energy_figures(t, joint_velocities, joint_efforts, *, period_s: float | None = None,
                   skip_periods: int = 2, com_t=None, com_xy=None, com_heading=None,
                   total_mass: float | None = None, c_t: float | None = None,
                   joint_positions=None, joint_reference=None,
                   joint_amplitude: float | None = None) -> EnergyFigures:
    """Energy figures of a joint-state record (see the module doc for the window).

    t: s (T,), strictly increasing. joint_velocities rad/s, joint_efforts N*m:
    (T, n). com_t s (K,), com_xy m (K, 2), com_heading rad (K,), optional: give
    com_t and com_xy for speed, cost of transport and tow efficiency; heading
    rate comes from com_heading, or without it from the direction of the
    per-period COM displacement. total_mass kg; c_t 1/s (the viscous tangential
    coefficient; tow efficiency is defined for viscous friction only).
    joint_positions and joint_reference rad (T, n) on the same times give the
    tracking error; joint_amplitude rad (2*alpha) its percentage.
    """
    t = _as_times('t', t)
    dq = _as_signal('joint_velocities', joint_velocities, len(t))
    tau = _as_signal('joint_efforts', joint_efforts, len(t))
    if dq.shape != tau.shape:
        raise ValueError(f'joint_velocities {dq.shape} and joint_efforts {tau.shape} differ')
    n_joints = dq.shape[1]
    if len(t) < 2:
        return EnergyFigures.empty(n_joints)
    start, end, periods = averaging_window(float(t[0]), float(t[-1]), period_s, skip_periods)
    duration = end - start
    if not duration > 0:
        return EnergyFigures.empty(n_joints)

    joint_power = tau * dq
    grid, joint_power_w = _window_samples(t, joint_power, start, end)
    power = joint_power_w.sum(axis=1)
    power_in = float(trapezoid(power, grid)) / duration
    power_per_joint = tuple(float(v) for v in trapezoid(joint_power_w, grid, axis=0) / duration)
    work_positive = float(trapezoid(np.maximum(power, 0.0), grid))
    work_negative = float(trapezoid(np.minimum(power, 0.0), grid))

    speed, heading_rate = NAN, NAN
    if com_t is not None or com_xy is not None:
        if com_t is None or com_xy is None:
            raise ValueError('give both com_t and com_xy, or neither')
        speed, heading_rate = _com_motion(_as_times('com_t', com_t), com_xy, com_heading,
                                          start, end, periods, period_s)
    mass = NAN if total_mass is None else _positive('total_mass', total_mass)
    cost_of_transport = _ratio(power_in, mass * STANDARD_GRAVITY * speed)
    tow_efficiency = NAN
    if c_t is not None:
        tow_efficiency = _ratio(_positive('c_t', c_t) * mass * speed ** 2, power_in)

    error_rms, error_percent = NAN, NAN
    if joint_positions is not None or joint_reference is not None:
        if joint_positions is None or joint_reference is None:
            raise ValueError('give both joint_positions and joint_reference, or neither')
        q = _as_signal('joint_positions', joint_positions, len(t))
        q_ref = _as_signal('joint_reference', joint_reference, len(t))
        if q.shape != q_ref.shape:
            raise ValueError(f'joint_positions {q.shape} and joint_reference {q_ref.shape} differ')
        squared = np.mean((q - q_ref) ** 2, axis=1)
        error_rms = math.sqrt(max(float(window_integral(t, squared, start, end)) / duration, 0.0))
        if joint_amplitude is not None:
            error_percent = 100.0 * error_rms / _positive('joint_amplitude', joint_amplitude)

    return EnergyFigures(
        duration_s=float(duration), periods_averaged=periods, power_in=power_in,
        power_in_peak=float(power.max()), work_positive=work_positive,
        work_negative=work_negative, power_per_joint=power_per_joint, speed=speed,
        heading_rate=heading_rate, cost_of_transport=cost_of_transport,
        tow_efficiency=tow_efficiency, tracking_error_rms=error_rms,
        tracking_error_percent=error_percent,
        period_s=NAN if period_s is None else float(period_s), window_start_s=float(start))


def _com_motion(com_t, com_xy, com_heading, start, end, periods, period_s):
    """(speed m/s, heading rate rad/s) of the COM over the window.

    Over whole periods the speed is the summed length of the per-period
    displacements (the chord of each cycle: the lateral sway cancels, a turning
    path is followed); otherwise the net displacement over the window.
    """
    xy = np.asarray(com_xy, dtype=float)
    if xy.shape != (len(com_t), 2):
        raise ValueError(f'com_xy must have shape ({len(com_t)}, 2), got {xy.shape}')
    if len(com_t) < 2:
        return NAN, NAN
    # Odometry may be sampled on other instants than joint states; accept a
    # window that overruns the odometry by up to one odometry interval.
    slack = float(np.median(np.diff(com_t)))
    if com_t[0] > start + slack or com_t[-1] < end - slack:
        return NAN, NAN
    boundaries = start + period_s * np.arange(periods + 1) if periods else np.array([start, end])
    points = np.column_stack([np.interp(boundaries, com_t, xy[:, k]) for k in range(2)])
    chords = np.diff(points, axis=0)
    speed = float(np.hypot(chords[:, 0], chords[:, 1]).sum()) / (end - start)
    heading_rate = NAN
    if com_heading is not None:
        heading = np.unwrap(np.asarray(com_heading, dtype=float).reshape(len(com_t)))
        heading_rate = float(np.interp(end, com_t, heading)
                             - np.interp(start, com_t, heading)) / (end - start)
    elif len(chords) >= 2:
        directions = np.unwrap(np.arctan2(chords[:, 1], chords[:, 0]))
        heading_rate = float(directions[-1] - directions[0]) / ((len(chords) - 1) * period_s)
    return float(speed), heading_rate


def _ratio(numerator: float, denominator: float) -> float:
    if not (math.isfinite(numerator) and math.isfinite(denominator)) or denominator <= 0:
        return NAN
    return numerator / denominator


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f'{name} must be a positive finite number, got {value!r}')
    return value


def _as_times(name: str, t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f'{name} must be one-dimensional, got shape {t.shape}')
    if not np.all(np.isfinite(t)):
        raise ValueError(f'{name} has non-finite values')
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{name} must be strictly increasing')
    return t


def _as_signal(name: str, values, length: int) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != length:
        raise ValueError(f'{name} must have shape ({length}, n_joints), got {values.shape}')
    if not np.all(np.isfinite(values)):
        raise ValueError(f'{name} has non-finite values')
    return values


class RollingEnergyMonitor:
    """Energy figures over the last ``window_s`` seconds of a live joint-state stream.

    window_s: s, how much history :meth:`figures` averages over; it should
    hold a few gait periods. period_s: s, the gait period if known (from the
    gait parameters), else it is detected from the joint angles
    (:func:`detect_period`). skip_periods: periods dropped at the start of the
    window (0 by default: the window rolls past the start-up transient).
    total_mass kg and c_t 1/s enable cost of transport and tow efficiency.

    Cumulative input work since the first sample (J, trapezoid over all
    samples, never trimmed) is kept in :attr:`work_total`.
    """

    def __init__(self, window_s: float, *, period_s: float | None = None,
                 total_mass: float | None = None, c_t: float | None = None,
                 skip_periods: int = 0, min_amplitude: float = 0.02):
        self.window_s = _positive('window_s', window_s)
        self.period_s = None if period_s is None else _positive('period_s', period_s)
        self.total_mass = None if total_mass is None else _positive('total_mass', total_mass)
        self.c_t = None if c_t is None else _positive('c_t', c_t)
        self.skip_periods = skip_periods
        self.min_amplitude = min_amplitude
        self._joints: collections.deque = collections.deque()  # (t, q, dq, tau)
        self._odom: collections.deque = collections.deque()    # (t, x, y, heading)
        self.work_total = 0.0   # J
        self.samples_total = 0
        self.restarts = 0       # times the clock went backwards and the history was dropped

    def reset(self) -> None:
        self._joints.clear()
        self._odom.clear()
        self.work_total = 0.0

    @property
    def latest_time(self) -> float | None:
        return self._joints[-1][0] if self._joints else None

    @property
    def latest_power(self) -> float:
        """W, instantaneous sum_i tau_i dq_i of the newest sample (NaN if none)."""
        if not self._joints:
            return NAN
        _, _, dq, tau = self._joints[-1]
        return float(np.dot(dq, tau))

    def push_joint_state(self, t: float, q: Sequence[float], dq: Sequence[float],
                         tau: Sequence[float]) -> None:
        """One joint-state sample: t s, q rad, dq rad/s, tau N*m (tail to head)."""
        sample = (float(t), np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
                  np.asarray(tau, dtype=float))
        if not (len(sample[1]) == len(sample[2]) == len(sample[3])):
            raise ValueError(f'q, dq, tau lengths differ: {len(sample[1])}, {len(sample[2])}, '
                             f'{len(sample[3])}')
        if self._joints:
            last_t, _, last_dq, last_tau = self._joints[-1]
            if sample[0] < last_t:
                # A restarted source (sim reset, bag replay): start again.
                self.reset()
                self.restarts += 1
            elif sample[0] == last_t:
                return
            elif len(sample[2]) != len(last_dq):
                raise ValueError(f'{len(sample[2])} joints after {len(last_dq)}')
            else:
                power = 0.5 * (np.dot(last_dq, last_tau) + np.dot(sample[2], sample[3]))
                self.work_total += float(power) * (sample[0] - last_t)
        self._joints.append(sample)
        self.samples_total += 1
        self._trim(self._joints, sample[0])

    def push_odom(self, t: float, x: float, y: float, heading: float) -> None:
        """One odometry sample: t s, COM x, y m (odom frame), heading rad."""
        t = float(t)
        if self._odom and t <= self._odom[-1][0]:
            if t < self._odom[-1][0]:
                self._odom.clear()
            else:
                return
        self._odom.append((t, float(x), float(y), float(heading)))
        self._trim(self._odom, t)

    def _trim(self, buffer: collections.deque, newest: float) -> None:
        while len(buffer) > 2 and buffer[1][0] <= newest - self.window_s:
            buffer.popleft()

    def _joint_arrays(self):
        """(t, q, dq, tau) of the buffered samples as arrays."""
        t = np.array([s[0] for s in self._joints])
        q, dq, tau = (np.array([s[k] for s in self._joints]) for k in (1, 2, 3))
        return t, q, dq, tau

    def current_period(self) -> float | None:
        """s, the given period, else the one detected in the buffered joint angles."""
        if self.period_s is not None:
            return self.period_s
        if len(self._joints) < 3:
            return None
        t, q, _, _ = self._joint_arrays()
        return detect_period(t, q, min_amplitude=self.min_amplitude)

    def figures(self) -> EnergyFigures:
        """Figures over the buffered window (see :func:`energy_figures`)."""
        if len(self._joints) < 2:
            n = len(self._joints[0][1]) if self._joints else 0
            return EnergyFigures.empty(n)
        period = self.current_period()
        t, _, dq, tau = self._joint_arrays()
        odom = {}
        if len(self._odom) >= 2:
            o = np.array(self._odom)
            odom = dict(com_t=o[:, 0], com_xy=o[:, 1:3], com_heading=o[:, 3])
        return energy_figures(t, dq, tau, period_s=period, skip_periods=self.skip_periods,
                              total_mass=self.total_mass, c_t=self.c_t, **odom)
