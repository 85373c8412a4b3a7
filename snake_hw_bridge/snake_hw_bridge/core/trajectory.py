"""Joint trajectories in, limited setpoints out (ROS-free).

A trajectory is validated once when it arrives (names, lengths, finite values,
increasing times) and then sampled at the control rate by linear
interpolation between its points, as ``snake_description.interface`` says.
Setpoints are then held inside the description's joint limits, and the step
from one setpoint to the next is bounded by the velocity limit, so a new
trajectory that starts far from the current pose is approached, not jumped to.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np


class TrajectoryRejected(ValueError):
    """A trajectory that must not reach the modules; the message is the reason."""


@dataclasses.dataclass(frozen=True)
class Trajectory:
    start_s: float             # s (node clock) at which time_from_start = 0
    times_s: np.ndarray        # (T,) s from start, strictly increasing
    positions: np.ndarray      # (T, n_joints) rad, in the description's joint order
    velocities: np.ndarray | None   # (T, n_joints) rad/s, or None if not given

    def sample(self, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(q rad, dq rad/s) at ``now_s``; before the first point its values, after the
        last point the last position with zero velocity (the trajectory holds)."""
        u = now_s - self.start_s
        times = self.times_s
        if u >= times[-1]:
            return self.positions[-1].copy(), np.zeros(self.positions.shape[1])
        if u <= times[0]:
            dq = self.velocities[0] if self.velocities is not None else np.zeros_like(
                self.positions[0])
            return self.positions[0].copy(), dq.copy()
        k = int(np.searchsorted(times, u, side='right')) - 1
        span = times[k + 1] - times[k]
        w = (u - times[k]) / span
        q = (1.0 - w) * self.positions[k] + w * self.positions[k + 1]
        if self.velocities is not None:
            dq = (1.0 - w) * self.velocities[k] + w * self.velocities[k + 1]
        else:
            dq = (self.positions[k + 1] - self.positions[k]) / span
        return q, dq


def make_trajectory(joint_names: Sequence[str], times_s: Sequence[float],
                    positions: Sequence[Sequence[float]], velocities: Sequence[Sequence[float]],
                    start_s: float, expected_names: Sequence[str]) -> Trajectory:
    """Validate a trajectory and put its joints in ``expected_names`` order.

    joint_names: the message's names (any order, each expected joint once).
    times_s: time_from_start of each point, s. positions: rad, one row a point.
    velocities: rad/s rows, each empty or as long as the names (all empty = not given).
    Raises :class:`TrajectoryRejected` with the reason.
    """
    names = list(joint_names)
    expected = list(expected_names)
    if len(set(names)) != len(names):
        raise TrajectoryRejected(f'duplicate joint names in {names}')
    if sorted(names) != sorted(expected):
        missing = sorted(set(expected) - set(names))
        unknown = sorted(set(names) - set(expected))
        raise TrajectoryRejected(f'joint names must be {expected}; missing {missing}, '
                                 f'unknown {unknown}')
    if len(positions) == 0:
        raise TrajectoryRejected('trajectory has no points')
    if len(times_s) != len(positions) or len(velocities) != len(positions):
        raise TrajectoryRejected('times, positions and velocities differ in point count')
    n = len(names)
    for k, row in enumerate(positions):
        if len(row) != n:
            raise TrajectoryRejected(f'point {k}: {len(row)} positions for {n} joints')
    given = [len(row) != 0 for row in velocities]
    if any(given) and not all(given):
        raise TrajectoryRejected('velocities given for some points only')
    for k, row in enumerate(velocities):
        if given[k] and len(row) != n:
            raise TrajectoryRejected(f'point {k}: {len(row)} velocities for {n} joints')
    times = np.asarray(times_s, dtype=float)
    q = np.asarray(positions, dtype=float)
    dq = np.asarray(velocities, dtype=float) if all(given) else None
    for label, values in (('time_from_start', times), ('positions', q), ('velocities', dq)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))[0])
            raise TrajectoryRejected(f'point {bad}: {label} not finite (NaN or inf)')
    if not np.isfinite(start_s):
        raise TrajectoryRejected(f'start time not finite: {start_s}')
    if times[0] < 0 or np.any(np.diff(times) <= 0):
        raise TrajectoryRejected(f'time_from_start must be >= 0 and strictly increasing, '
                                 f'got {times.tolist()}')
    order = [names.index(name) for name in expected]
    return Trajectory(float(start_s), times, q[:, order],
                      None if dq is None else dq[:, order])


@dataclasses.dataclass(frozen=True)
class SetpointLimiter:
    """The description's joint limits applied to a setpoint stream.

    position_limit: rad (symmetric); velocity_limit: rad/s.
    """
    position_limit: float
    velocity_limit: float

    def apply(self, q: np.ndarray, dq: np.ndarray, previous_q: np.ndarray | None,
              dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """(q, dq, clamped): positions inside the limit and at most ``velocity_limit*dt``
        from ``previous_q``; velocities inside the limit, zero where the position limit
        stopped a joint, and the slew velocity where the step bound moved it."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        beyond = np.abs(q) > self.position_limit
        limited_q = np.clip(q, -self.position_limit, self.position_limit)
        limited_dq = np.where(beyond, 0.0, np.clip(dq, -self.velocity_limit, self.velocity_limit))
        slewing = np.zeros(q.shape, bool)
        if previous_q is not None:
            max_step = self.velocity_limit * dt
            slewing = np.abs(limited_q - previous_q) > max_step
            direction = np.sign(limited_q - previous_q)
            limited_q = np.where(slewing, previous_q + direction * max_step, limited_q)
            limited_dq = np.where(slewing, direction * self.velocity_limit, limited_dq)
        clamped = bool(np.any(beyond | slewing) or np.any(np.abs(dq) > self.velocity_limit))
        return limited_q, limited_dq, clamped
