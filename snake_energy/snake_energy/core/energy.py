"""Mechanical energy figures from joint states (and a pose source when there is one).

ROS-free (NumPy only). The live energy monitor (``energy_monitor`` node, sim or
hardware), the bag report and the tests use these functions; every figure is
defined once, in :mod:`snake_energy.core.figures`, which the dynamics core's
rollouts use too, so the simulator and the robot agree by construction.

Signals, all SI: ``t`` s, joint positions rad, velocities ``dq`` rad/s and
efforts ``tau`` N*m with shape (T, n_joints) (joint 1 = tail, array index 0).
Pose sources (REP-105): the URDF ``base_link`` pose (link 1's tail tip, link 1's
yaw) in ``odom`` as /odom carries it, from which the COM and the body heading are
computed with the description's kinematics; or a COM track directly.

Averaging window: :func:`snake_energy.core.figures.averaging_window` (skip
``skip_periods`` periods, 2 by default as in the dynamics core, then whole
periods; ``periods_averaged`` 0 marks a window that is not whole periods). Means
are exact integrals of the piecewise-linear interpolant of the samples over the
window, except for joint power: each joint-state sample's effort is the mean over
the interval since the previous sample (what the modules' FEEDBACK and the simulator
report), so with joint positions the work is effort times displacement per interval
(:func:`snake_energy.core.figures.interval_work`), without them effort times
velocity over the interval (:func:`~snake_energy.core.figures.interval_integral`);
positive and negative work clip it per interval.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from typing import Sequence

import numpy as np

from snake_description.description import STANDARD_GRAVITY
from snake_energy.core import figures as fig
from snake_energy.core.figures import window_integral  # noqa: F401  (this module's API)

NAN = math.nan


@dataclasses.dataclass(frozen=True)
class EnergyFigures:
    """Energy and locomotion figures over one averaging window (SI units).

    Fields that need an input that was not given are NaN (see each field);
    definitions in :mod:`snake_energy.core.figures`.
    """
    duration_s: float              # s, length of the averaging window
    periods_averaged: int          # whole gait periods in the window (0: not period-aligned)
    power_in: float                # W, mean of P_in = sum_i tau_i * dphi_i
    power_in_peak: float           # W, max of P_in over the window samples
    work_positive: float           # J, integral of max(P_in, 0)
    work_negative: float           # J, integral of min(P_in, 0) (<= 0, regenerative)
    power_per_joint: tuple         # W, mean of tau_i * dphi_i per joint, tail to head
    speed: float                   # m/s, net COM displacement / time, + toward the head (NaN: no pose)
    heading_rate: float            # rad/s, body rotation / time, CCW positive (NaN: no heading)
    cost_of_transport: float       # 1, P_in / (m_total g |v|) (NaN without mass or speed)
    tow_efficiency: float          # 1, C_T m_total v^2 / P_in (NaN unless c_t given)
    tracking_error_rms: float      # rad, RMS of q - q_ref over joints and time
    tracking_error_percent: float  # %, tracking_error_rms / joint amplitude (2*alpha)
    period_s: float = NAN          # s, gait period used (given or detected; NaN if none)
    window_start_s: float = NAN    # s, time of the window start (same clock as t)
    arc_speed: float = NAN         # m/s, summed per-period chords / time (path speed on a curve)
    turning_radius: float = NAN    # m, arc_speed / heading_rate (inf: straight)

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
    """(start s, end s, whole periods): :func:`snake_energy.core.figures.averaging_window`."""
    if isinstance(skip_periods, bool) or not isinstance(skip_periods, int) or skip_periods < 0:
        raise ValueError(f'skip_periods must be an integer >= 0, got {skip_periods!r}')
    if period_s is not None and math.isfinite(period_s) and not period_s > 0:
        raise ValueError(f'period_s must be > 0, got {period_s}')
    return fig.averaging_window(t_first, t_last, period_s, skip_periods)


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
                   base_t=None, base_pose=None, link_length: float | None = None,
                   total_mass: float | None = None, c_t: float | None = None,
                   gravity: float = STANDARD_GRAVITY, joint_positions=None, joint_reference=None,
                   joint_amplitude: float | None = None) -> EnergyFigures:
    """Energy figures of a joint-state record (see the module doc for the window).

    t: s (T,), strictly increasing. joint_velocities rad/s, joint_efforts N*m:
    (T, n). A pose source gives speed, heading rate, cost of transport and tow
    efficiency: either ``base_t`` s (K,) with ``base_pose`` (K, 3) [x m, y m, yaw rad]
    of the URDF base_link in odom (REP-105, what /odom carries), plus
    ``joint_positions`` and ``link_length`` m for the body's COM and heading; or a COM
    track ``com_t`` s (K,), ``com_xy`` m (K, 2) with the body heading ``com_heading``
    rad (K,) (without it the speed is unsigned and the heading rate NaN).
    total_mass kg; c_t 1/s (the viscous tangential coefficient; tow efficiency is
    defined for viscous friction here); gravity m/s^2 (the description's).
    joint_positions rad (T, n) on the same times make the joint work effort times
    displacement per interval (see the module doc); with joint_reference rad they give the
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
    q = None if joint_positions is None else _as_signal('joint_positions', joint_positions, len(t))

    widths = np.clip(t[1:], start, end) - np.clip(t[:-1], start, end)   # s, inside the window
    if q is not None:
        joint_work, interval_work = fig.interval_work(t, q, tau, start, end)
    else:
        joint_power_w = fig.joint_power(tau, dq)
        joint_work = fig.interval_integral(t, joint_power_w, start, end)
        interval_work = joint_power_w.sum(axis=1)[1:] * widths
    counted = widths > 0
    interval_power = interval_work[counted] / widths[counted]   # W, per interval
    power_in = float(np.sum(joint_work)) / duration
    power_per_joint = tuple(float(v) / duration for v in joint_work)
    work_positive = float(np.sum(np.maximum(interval_work, 0.0)))
    work_negative = float(np.sum(np.minimum(interval_work, 0.0)))

    boundaries = fig.window_boundaries(start, period_s, periods, end)
    motion = _locomotion(t, q, boundaries, com_t, com_xy, com_heading, base_t, base_pose,
                         link_length)
    speed = motion['speed']
    mass = NAN if total_mass is None else _positive('total_mass', total_mass)
    cost_of_transport = fig.cost_of_transport(power_in, mass, speed, gravity)
    tow_efficiency = NAN
    if c_t is not None:
        tow_efficiency = fig.tow_efficiency(power_in, mass, speed, c_t=_positive('c_t', c_t))

    error_rms, error_percent = NAN, NAN
    if joint_reference is not None:
        if q is None:
            raise ValueError('joint_reference needs joint_positions')
        q_ref = _as_signal('joint_reference', joint_reference, len(t))
        if q.shape != q_ref.shape:
            raise ValueError(f'joint_positions {q.shape} and joint_reference {q_ref.shape} differ')
        squared = np.mean((q - q_ref) ** 2, axis=1)
        error_rms = math.sqrt(max(float(fig.window_mean(t, squared, start, end)), 0.0))
        if joint_amplitude is not None:
            error_percent = 100.0 * error_rms / _positive('joint_amplitude', joint_amplitude)

    return EnergyFigures(
        duration_s=float(duration), periods_averaged=periods, power_in=power_in,
        power_in_peak=float(interval_power.max()) if len(interval_power) else NAN,
        work_positive=work_positive,
        work_negative=work_negative, power_per_joint=power_per_joint, speed=speed,
        heading_rate=motion['heading_rate'], cost_of_transport=cost_of_transport,
        tow_efficiency=tow_efficiency, tracking_error_rms=error_rms,
        tracking_error_percent=error_percent,
        period_s=NAN if period_s is None else float(period_s), window_start_s=float(start),
        arc_speed=motion['arc_speed'], turning_radius=motion['turning_radius'])


_NO_MOTION = {'speed': NAN, 'arc_speed': NAN, 'heading_rate': NAN, 'turning_radius': NAN}


def _locomotion(t, q, boundaries, com_t, com_xy, com_heading, base_t, base_pose, link_length):
    """:func:`snake_energy.core.figures.locomotion` from whichever pose source was given."""
    if base_t is not None or base_pose is not None:
        if base_t is None or base_pose is None or q is None or link_length is None:
            raise ValueError('a base pose needs base_t, base_pose, joint_positions and link_length')
        base_t, pose = _track('base_t', base_t, 'base_pose', base_pose, 3)
        if not _covers(base_t, boundaries):
            return dict(_NO_MOTION)
        # The body's COM and heading at each pose sample (joint angles interpolated to its
        # stamp), then interpolated at the boundaries as the dynamics core does.
        pose = np.column_stack([pose[:, :2], np.unwrap(pose[:, 2])])
        q_at = np.column_stack([np.interp(base_t, t, column) for column in q.T])
        com, heading = fig.body_com_and_heading(pose, q_at, _positive('link_length', link_length))
        return fig.locomotion_from_samples(base_t, com, heading, boundaries)
    if com_t is None and com_xy is None:
        return dict(_NO_MOTION)
    if com_t is None or com_xy is None:
        raise ValueError('give both com_t and com_xy, or neither')
    com_t, xy = _track('com_t', com_t, 'com_xy', com_xy, 2)
    if not _covers(com_t, boundaries):
        return dict(_NO_MOTION)
    if com_heading is not None:
        return fig.locomotion_from_samples(com_t, xy, np.asarray(com_heading, dtype=float).reshape(-1),
                                           boundaries)
    # No heading: the chords' own directions stand for it (unsigned speed); the heading
    # rate is how they turn from the first period to the last.
    points = np.column_stack([np.interp(boundaries, com_t, xy[:, k]) for k in range(2)])
    chords = np.diff(points, axis=0)
    directions = np.unwrap(np.arctan2(chords[:, 1], chords[:, 0]))
    headings = np.concatenate([directions[:1], 0.5 * (directions[1:] + directions[:-1]), directions[-1:]])
    motion = fig.locomotion(points, headings, boundaries[-1] - boundaries[0])
    if len(chords) < 2:
        return motion | {'heading_rate': NAN, 'turning_radius': NAN}
    rate = float(directions[-1] - directions[0]) / (boundaries[-2] - boundaries[0])
    radius = motion['arc_speed'] / rate if abs(rate) * (boundaries[-1] - boundaries[0]) \
        > fig.TURN_THRESHOLD_RAD else math.inf
    return motion | {'heading_rate': rate, 'turning_radius': radius}


def _track(times_name: str, times, values_name: str, values, columns: int):
    """(times (K,), values (K, columns)) of a pose source, checked."""
    times = _as_times(times_name, times)
    values = np.asarray(values, dtype=float)
    if values.shape != (len(times), columns):
        raise ValueError(f'{values_name} must have shape ({len(times)}, {columns}), got {values.shape}')
    return times, values


def _covers(samples_t, boundaries) -> bool:
    """Whether the samples span the window: pose sources may be sampled on other instants
    than joint states, so up to one of their intervals of overrun is accepted."""
    if len(samples_t) < 2:
        return False
    slack = float(np.median(np.diff(samples_t)))
    return samples_t[0] <= boundaries[0] + slack and samples_t[-1] >= boundaries[-1] - slack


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
    total_mass kg and c_t 1/s enable cost of transport and tow efficiency;
    gravity m/s^2. link_length m: the odometry pushed is the base_link pose
    (REP-105, what /odom carries; the COM and heading follow from the joint
    angles); without it, the odometry is taken as a COM track.

    Cumulative input work since the first sample (J, each sample's effort times the
    displacement over the interval it ends, never trimmed) is kept in :attr:`work_total`.
    """

    def __init__(self, window_s: float, *, period_s: float | None = None,
                 total_mass: float | None = None, c_t: float | None = None,
                 skip_periods: int = 0, min_amplitude: float = 0.02,
                 link_length: float | None = None, gravity: float = STANDARD_GRAVITY):
        self.window_s = _positive('window_s', window_s)
        self.period_s = None if period_s is None else _positive('period_s', period_s)
        self.total_mass = None if total_mass is None else _positive('total_mass', total_mass)
        self.c_t = None if c_t is None else _positive('c_t', c_t)
        self.link_length = None if link_length is None else _positive('link_length', link_length)
        self.gravity = _positive('gravity', gravity)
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
            last_t, last_q, last_dq, _ = self._joints[-1]
            if sample[0] < last_t:
                # A restarted source (sim reset, bag replay): start again.
                self.reset()
                self.restarts += 1
            elif sample[0] == last_t:
                return
            elif len(sample[2]) != len(last_dq):
                raise ValueError(f'{len(sample[2])} joints after {len(last_dq)}')
            else:
                # Mean effort times displacement over the interval (figures.interval_work).
                self.work_total += float(np.dot(sample[3], sample[1] - last_q))
        self._joints.append(sample)
        self.samples_total += 1
        self._trim(self._joints, sample[0])

    def push_odom(self, t: float, x: float, y: float, heading: float) -> None:
        """One odometry sample: t s; x, y m (odom frame), heading rad of base_link (of the
        COM and body heading when the monitor has no ``link_length``)."""
        t = float(t)
        if self._odom and t <= self._odom[-1][0]:
            if t < self._odom[-1][0]:
                self._odom.clear()
            else:
                return
        self._odom.append((t, float(x), float(y), float(heading)))
        self._trim(self._odom, t)

    def clear_odometry(self) -> None:
        """Forget the pose samples (the pose source changed: its frame is another)."""
        self._odom.clear()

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
        t, q, dq, tau = self._joint_arrays()
        odom = {}
        if len(self._odom) >= 2:
            o = np.array(self._odom)
            # A pose source that comes late (the model odometry, a period behind) ends
            # the window where both exist, so that its whole periods have poses.
            lagging = (t > o[-1, 0]) & (t > t[0])
            if lagging.any() and (~lagging).sum() >= 2:
                t, q, dq, tau = (x[~lagging] for x in (t, q, dq, tau))
            if self.link_length is not None:
                odom = dict(base_t=o[:, 0], base_pose=o[:, 1:4], link_length=self.link_length)
            else:
                odom = dict(com_t=o[:, 0], com_xy=o[:, 1:3], com_heading=o[:, 3])
        return energy_figures(t, dq, tau, period_s=period, skip_periods=self.skip_periods,
                              total_mass=self.total_mass, c_t=self.c_t, gravity=self.gravity,
                              joint_positions=q, **odom)
