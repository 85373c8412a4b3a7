"""Split a recording into gait segments, ROS-free.

With the gait node's status in the bag (``/diagnostics``, 1 Hz), a new
segment starts where the gait's enable state toggles or its parameters
(alpha, beta, gamma, omega) change.  While the gait node slews from one set to
the next, every status differs from the one before; such changing statuses
join the segment of the set they settle on, whose first ``skip_periods``
periods the energy average skips anyway.  A boundary is placed at the last
status that still shows the old gait, so resolution is the status period.

Without gait status, segments come from the joint motion: runs where the RMS
joint speed, smoothed over a window, is above a threshold (moving) or below
(still), each at least ``min_duration_s`` long; with no such split, the whole
recording is one segment.  The gait period of a moving segment is then
detected from its joint angles (``snake_energy.core.energy.detect_period``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_description.serpenoid_params import SerpenoidParams

# Relative tolerance on parameter equality: the gait node prints 6 digits.
PARAMETER_RTOL = 1e-5
MOTION_THRESHOLD_RAD_S = 0.05
MOTION_WINDOW_S = 1.0
MIN_SEGMENT_S = 1.0


@dataclasses.dataclass(frozen=True)
class Segment:
    """A stretch of one gait, times in ns on the joint-state clock.

    source: 'gait_status' (from the gait node's status), 'joint_motion'
    (detected from the joint velocities) or 'whole_bag'.
    params: the gait's parameters when known; enabled: gait on/off (None if
    unknown).
    """
    start_ns: int
    end_ns: int
    source: str
    enabled: bool | None = None
    params: SerpenoidParams | None = None

    @property
    def period_s(self) -> float | None:
        """s, 2*pi/|omega| for a running gait with known parameters, else None."""
        if self.params is None or self.enabled is False or self.params.omega == 0:
            return None
        return self.params.period

    @property
    def joint_amplitude(self) -> float | None:
        """rad, 2*alpha when the parameters are known and the gait is on."""
        if self.params is None or self.enabled is False or self.params.alpha == 0:
            return None
        return self.params.joint_amplitude


def _same_params(a: SerpenoidParams, b: SerpenoidParams) -> bool:
    return all(math.isclose(getattr(a, k), getattr(b, k), rel_tol=PARAMETER_RTOL,
                            abs_tol=1e-9) for k in ('alpha', 'beta', 'gamma', 'omega'))


def segments_from_gait_status(statuses, start_ns: int, end_ns: int) -> list[Segment]:
    """Segments covering [start_ns, end_ns] from time-ordered GaitStatus samples."""
    statuses = [s for s in statuses if s.t_ns <= end_ns]
    if not statuses:
        return [Segment(start_ns, end_ns, 'whole_bag')]
    runs = []   # [first status, last status, settled: last two statuses agreed]
    for status in statuses:
        if runs:
            run = runs[-1]
            last = run[1]
            same = _same_params(status.params, last.params)
            if status.enabled == last.enabled and (same or not run[2]):
                run[1], run[2] = status, same
                continue
        # A run opened by a parameter change is unsettled until two statuses agree.
        runs.append([status, status, not runs or _same_params(status.params, runs[-1][1].params)])
    segments = []
    for k, (_, last, _) in enumerate(runs):
        seg_start = start_ns if k == 0 else runs[k - 1][1].t_ns
        seg_end = end_ns if k == len(runs) - 1 else last.t_ns
        if seg_end > seg_start:
            segments.append(Segment(seg_start, seg_end, 'gait_status', last.enabled,
                                    last.params))
    return segments


def _smoothed_mean_square(t: np.ndarray, velocity: np.ndarray, window_s: float) -> np.ndarray:
    """(rad/s)^2, centred moving average over window_s of the joints' mean dphi^2."""
    speed_sq = np.mean(np.asarray(velocity, dtype=float) ** 2, axis=1)
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (speed_sq[1:] + speed_sq[:-1])
                                                 * np.diff(t))))
    lo = np.clip(t - window_s / 2, t[0], t[-1])
    hi = np.clip(t + window_s / 2, t[0], t[-1])
    span = np.maximum(hi - lo, 1e-12)
    return np.maximum((np.interp(hi, t, integral) - np.interp(lo, t, integral)) / span, 0.0)


def _runs(labels: np.ndarray) -> list:
    """[first index, last index, label] of each run of equal labels."""
    edges = np.flatnonzero(np.diff(labels.astype(int))) + 1
    bounds = [0, *edges.tolist(), len(labels)]
    return [[bounds[k], bounds[k + 1] - 1, bool(labels[bounds[k]])]
            for k in range(len(bounds) - 1)]


def segments_from_motion(t_ns: np.ndarray, velocity: np.ndarray, *,
                         threshold_rad_s: float = MOTION_THRESHOLD_RAD_S,
                         window_s: float = MOTION_WINDOW_S,
                         min_duration_s: float = MIN_SEGMENT_S) -> list[Segment]:
    """Moving/still segments from joint velocities rad/s (T, n) at t_ns (T,).

    A sample is moving when the smoothed RMS joint speed exceeds the
    threshold.  Each moving run's edges are then moved to where the smoothed
    mean square crosses half the run's median level: for a centred window that
    is where the motion starts or stops, not half a window early or late.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    t = (t_ns - t_ns[0]) * 1e-9
    mean_square = _smoothed_mean_square(t, velocity, window_s)
    moving = mean_square > threshold_rad_s ** 2
    for first, last, on in _runs(moving):
        if on:
            half_level = 0.5 * float(np.median(mean_square[first:last + 1]))
            above = np.flatnonzero(mean_square[first:last + 1] >= half_level) + first
            moving[first:last + 1] = False
            moving[above[0]:above[-1] + 1] = True
    # Fold runs shorter than min_duration_s into the run before (the first into the next).
    merged: list = []
    for run in _runs(moving):
        if merged and (t[run[1]] - t[run[0]] < min_duration_s or merged[-1][2] == run[2]):
            merged[-1][1] = run[1]
        else:
            merged.append(run)
    if len(merged) > 1 and t[merged[0][1]] - t[merged[0][0]] < min_duration_s:
        merged[1][0] = merged[0][0]
        merged.pop(0)
    if len(merged) == 1:
        return [Segment(int(t_ns[0]), int(t_ns[-1]), 'whole_bag')]
    # Adjacent segments share their boundary sample.
    return [Segment(int(t_ns[a]), int(t_ns[min(b + 1, len(t_ns) - 1)]), 'joint_motion',
                    enabled=on) for a, b, on in merged]
