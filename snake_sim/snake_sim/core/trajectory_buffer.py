"""The latest joint trajectory, sampled at the control rate, with stale-input hold.

ROS-free. The sim node (and any controller that takes
``trajectory_msgs/JointTrajectory``) hands each received trajectory to
:meth:`TrajectoryBuffer.accept` and asks :meth:`TrajectoryBuffer.sample` for
the servo reference at each control instant. All times are seconds on the
controller's own timeline (the sim's physics time).

Semantics (the shared interface in ``snake_description.interface``):
  * joint names may come in any order; every joint of the robot must be there;
  * a trajectory starts at its stamp, or at its receipt if the stamp is zero
    (as joint_trajectory_controller does); a new one replaces the old from its
    first point on, earlier points of the old one stay;
  * between two points that both carry velocities, cubic Hermite
    interpolation (position and velocity continuous, as
    joint_trajectory_controller does), so a gap left by lost messages follows
    the motion instead of cutting its chord; otherwise linear, a point without
    velocities getting the slope of the positions; before the first point the
    first is used; if the first point lies after the start and the current pose
    is known, the trajectory starts from that pose;
  * after the last point the last position is held with zero velocity (``ended``);
  * no trajectory received within ``timeout_s`` (``stale``), none received yet
    (``no_input``), disabled (``disabled``) or emergency-stopped (``estop``): the
    reference holds the measured pose at the moment the hold began, zero velocity;
  * the emergency stop latches until :meth:`set_enabled` (True); enabling again
    drops the old trajectory, so only fresh input moves the robot;
  * what is accepted and how the reference is limited is the bridge's rule
    (:mod:`snake_description.trajectory_rules`): the same rejections with the same
    reasons (a NaN or inf velocity included), positions clamped to the joint limit,
    velocities to the velocity limit, and each sample at most ``velocity_limit x`` the
    elapsed time from the previous one, so a jump (a trajectory far from the pose, a
    resume after a hold) becomes a ramp at the velocity limit.
"""
from __future__ import annotations

import collections
import dataclasses
import enum
import math
from typing import Sequence

import numpy as np

from snake_description import trajectory_sampling
from snake_description.trajectory_rules import (  # noqa: F401  (MAX_TRAJECTORY_POINTS re-exported)
    MAX_TRAJECTORY_POINTS,
    SetpointLimiter,
    TrajectoryRejected,
    validate_trajectory,
)

# A trajectory that cannot be used; the message says why. The bridge's exception (one rule).
TrajectoryError = TrajectoryRejected
# s: instants closer than this are the same one. A step's time is k * dt and a point's is
# stamp + time_from_start, so one instant can differ by a rounding (8040 * 0.001 >
# 8.04): a step at a trajectory's last point then sampled past it (zero velocity, a
# one-step torque spike of ~-30 W in starved runs). Far below any step, far above the
# rounding of float seconds (2.4e-7 s even at epoch times).
SAME_INSTANT_S = 1e-6
# The stream pace: the median of the intervals between the first points of the last
# STREAM_HISTORY trajectories; a follower may run STREAM_LEAD_INTERVALS of them past
# the newest (one for the next message to be due, one for its delivery).
STREAM_HISTORY = 9
STREAM_LEAD_INTERVALS = 2.0


class ReferenceStatus(enum.Enum):
    TRACKING = 'tracking'
    ENDED = 'ended'          # past the last point: holding it
    NO_INPUT = 'no_input'    # nothing received yet
    STALE = 'stale'          # nothing received within the timeout
    DISABLED = 'disabled'
    ESTOP = 'estop'

    @property
    def holds_pose(self) -> bool:
        """True when the reference is the pose held at the start of the hold."""
        return self not in (ReferenceStatus.TRACKING, ReferenceStatus.ENDED)


@dataclasses.dataclass(frozen=True)
class ReferenceSample:
    """Servo references at the requested times: q rad, dq rad/s, shape (k, n_joints)."""
    q: np.ndarray
    dq: np.ndarray
    status: ReferenceStatus   # at the last requested time


@dataclasses.dataclass(frozen=True)
class _Points:
    times: np.ndarray        # s, absolute, strictly increasing, (P,)
    positions: np.ndarray    # rad, (P, n)
    velocities: np.ndarray   # rad/s, (P, n)
    given: np.ndarray        # bool (P,): velocities came with the point (not a slope)


class TrajectoryBuffer:
    """joint_names: the robot's joints in its own order (tail to head).
    timeout_s: s of controller time without a new trajectory before ``stale``.
    position_limit: rad, symmetric; points beyond it are clipped and counted.
    velocity_limit: rad/s; point velocities beyond it are clipped.
    Both limit the sampled reference as the bridge limits its setpoints
    (:class:`~snake_description.trajectory_rules.SetpointLimiter`): inside the limits,
    and each sample at most ``velocity_limit x`` the time since the previous one from it.
    """

    def __init__(self, joint_names: Sequence[str], *, timeout_s: float,
                 position_limit: float = math.inf, velocity_limit: float = math.inf):
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f'timeout_s must be a positive finite number, got {timeout_s!r}')
        self.joint_names = tuple(joint_names)
        self.timeout_s = float(timeout_s)
        self.position_limit = float(position_limit)
        self.velocity_limit = float(velocity_limit)
        self.limiter = SetpointLimiter(self.position_limit, self.velocity_limit)
        self._reference: tuple[float, np.ndarray] | None = None   # (s, rad) the last sample
        self._index = {name: k for k, name in enumerate(self.joint_names)}
        self._points: _Points | None = None
        self._last_received: float | None = None
        self._enabled = True
        self._estopped = False
        self._hold: np.ndarray | None = None
        # first-point times (s) of the latest trajectories: a sender's stream pace
        self._stream: collections.deque[float] = collections.deque(maxlen=STREAM_HISTORY)
        self.status = ReferenceStatus.NO_INPUT
        # counters for diagnostics
        self.accepted = 0
        self.rejected = 0
        self.last_error = ''
        self.stale_events = 0
        self.clipped_points = 0
        self.limited_samples = 0     # samples the limiter changed (limit or step bound)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def enabled(self) -> bool:
        return self._enabled and not self._estopped

    def set_enabled(self, on: bool) -> None:
        """Follow trajectories (True, also clears an emergency stop) or hold (False)."""
        if on and not self.enabled:
            self._points = None
            self._last_received = None
            self._stream.clear()
        self._enabled = bool(on)
        if on:
            self._estopped = False

    @property
    def end_s(self) -> float | None:
        """s, time of the last buffered point (None: no trajectory buffered)."""
        return None if self._points is None else float(self._points.times[-1])

    @property
    def stream_horizon_s(self) -> float | None:
        """s, how far a follower may run ahead of the newest trajectory while a sender
        streams them: STREAM_LEAD_INTERVALS of the sender's interval (the median between
        first points) past the newest one's first point. Beyond it the follower would be
        running on a prediction the sender may already have revised (a gait that starts,
        turns or stops), so a follower that can wait (the sim on its own clock) waits
        there. Anchored at the sender's time, not the receipt: a sender whose clock lags
        (a gait starved on a busy machine) holds the follower back with it. None: fewer
        than three trajectories since the last enable or :meth:`forget_stream_pace`."""
        if len(self._stream) < 3:
            return None
        interval = max(float(np.median(np.diff(self._stream))), 0.0)
        return self._stream[-1] + STREAM_LEAD_INTERVALS * interval

    def forget_stream_pace(self) -> None:
        """Drop the sender's pace (a follower that waited in vain at the stream horizon:
        the sender has slowed down or stopped); three new trajectories set it again."""
        self._stream.clear()

    @property
    def stale_after_s(self) -> float | None:
        """s, the time from which samples are stale without a new trajectory (None: none
        received since the last enable)."""
        return None if self._last_received is None else self._last_received + self.timeout_s

    def emergency_stop(self) -> None:
        """Hold the pose now and ignore trajectories until enabled again."""
        self._estopped = True
        self._points = None
        self._stream.clear()

    def accept(self, received_s: float, joint_names: Sequence[str], time_from_start,
               positions, velocities=None, *, start_s: float | None = None,
               current_positions=None) -> None:
        """Take a trajectory received at ``received_s`` (s, controller time).

        time_from_start: s (P,); positions rad (P, m) in the order of
        ``joint_names``; velocities rad/s (P, m), or None / NaN where absent;
        start_s: s, the trajectory's start (None: at receipt); current_positions
        rad (n,) in the robot's order, used when the first point lies ahead.
        Raises :class:`TrajectoryError` (and counts it) if the trajectory is unusable.
        """
        try:
            points = self._validated(received_s if start_s is None else start_s, joint_names,
                                     time_from_start, positions, velocities, current_positions)
        except TrajectoryError as exc:
            self.rejected += 1
            self.last_error = str(exc)
            raise
        self.accepted += 1
        if not self.enabled:
            return
        self._last_received = float(received_s)
        old = self._points
        if not self._stream or points.times[0] > self._stream[-1]:
            self._stream.append(float(points.times[0]))
        if old is not None:
            keep = old.times < points.times[0]
            points = _Points(*(np.concatenate((getattr(old, f.name)[keep],
                                               getattr(points, f.name)))
                               for f in dataclasses.fields(_Points)))
        self._points = points

    def _validated(self, start_s, joint_names, time_from_start, positions, velocities,
                   current_positions) -> _Points:
        if velocities is None:
            velocities = [()] * len(positions)
        # The bridge's rule (snake_description.trajectory_rules): names, lengths, finite
        # values (a NaN velocity is refused, an empty row is "not given"), increasing times,
        # the point bound.
        times, q, dq = validate_trajectory(joint_names, time_from_start, positions, velocities,
                                           self.joint_names)
        if not math.isfinite(start_s):
            raise TrajectoryError(f'start time not finite: {start_s}')
        # Points beyond the limits are clamped, as the bridge clamps its setpoints: the
        # Hermite segments then stay near the limit (a 1e6 rad/s velocity would swing
        # them far past it) and the limiter in sample() does the rest.
        beyond = np.abs(q) > self.position_limit
        if np.any(beyond):
            self.clipped_points += int(np.any(beyond, axis=1).sum())
            q = np.clip(q, -self.position_limit, self.position_limit)
        if dq is not None:
            dq = np.where(beyond, 0.0, np.clip(dq, -self.velocity_limit, self.velocity_limit))
        else:
            dq = np.full_like(q, math.nan)
        times = start_s + times
        if times[0] > start_s and current_positions is not None:
            times = np.concatenate(([start_s], times))
            q = np.vstack((np.clip(np.asarray(current_positions, dtype=float),
                                   -self.position_limit, self.position_limit), q))
            dq = np.vstack((np.zeros(self.n_joints), dq))
        return _Points(times, q, *trajectory_sampling.with_slopes(times, q, dq))

    def sample(self, times, current_positions) -> ReferenceSample:
        """References at ``times`` (s, increasing, shape (k,)).

        current_positions: rad (n,), the measured pose, captured as the hold
        pose when a hold begins.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        k, n = len(times), self.n_joints
        status = np.full(k, ReferenceStatus.TRACKING, dtype=object)
        q, dq = np.zeros((k, n)), np.zeros((k, n))
        points = self._points
        if self._estopped:
            status[:] = ReferenceStatus.ESTOP
        elif not self._enabled:
            status[:] = ReferenceStatus.DISABLED
        elif points is None:
            status[:] = ReferenceStatus.NO_INPUT
        else:
            points = self._points = _drop_before(points, times[0]) if k else points
            fresh = times <= self._last_received + self.timeout_s + SAME_INSTANT_S
            ended = fresh & (times > points.times[-1] + SAME_INSTANT_S)
            status[~fresh] = ReferenceStatus.STALE
            status[ended] = ReferenceStatus.ENDED
            q[fresh], dq[fresh] = _interpolate(points, times[fresh])
            dq[ended] = 0.0
        holding = np.array([s.holds_pose for s in status], dtype=bool)
        if np.any(holding):
            if self._hold is None:
                self._hold = np.asarray(current_positions, dtype=float).copy()
            q[holding], dq[holding] = self._hold, 0.0
        if k and not status[-1].holds_pose:
            self._hold = None
        q, dq = self._limited(times, q, dq, current_positions)
        if k:
            new = status[-1]
            if new is ReferenceStatus.STALE and self.status is not ReferenceStatus.STALE:
                self.stale_events += 1
            self.status = new
        return ReferenceSample(q, dq, self.status)


    def _limited(self, times, q, dq, current_positions):
        """The references through the limiter, sample by sample: the first sample steps
        from the last one (or from the measured pose), so a resume after a hold ramps."""
        if not np.isfinite(self.velocity_limit) and not np.isfinite(self.position_limit):
            return q, dq
        if self._reference is None:
            self._reference = (times[0], np.asarray(current_positions, dtype=float))
        t_last, q_last = self._reference
        slew = np.isfinite(self.velocity_limit)
        for j, t in enumerate(times):
            q[j], dq[j], clamped = self.limiter.apply(q[j], dq[j], q_last if slew else None,
                                                      max(t - t_last, 0.0))
            self.limited_samples += clamped
            t_last, q_last = t, q[j]
        if len(times):
            self._reference = (t_last, q_last.copy())
        return q, dq

    def forget_reference(self) -> None:
        """The plant was reset: the next sample steps from the measured pose."""
        self._reference = None


def _drop_before(points: _Points, t: float) -> _Points:
    """The points still needed from time t on (the last one at or before t stays)."""
    first = int(np.searchsorted(points.times, t, side='right')) - 1
    if first <= 0:
        return points
    return _Points(*(getattr(points, f.name)[first:] for f in dataclasses.fields(_Points)))


def _interpolate(points: _Points, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities at ``times``, clamped at both ends (the shared rule,
    :mod:`snake_description.trajectory_sampling`)."""
    return trajectory_sampling.interpolate(points.times, points.positions, points.velocities,
                                           points.given, times)
