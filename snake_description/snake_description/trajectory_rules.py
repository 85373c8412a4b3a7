"""The one rule for joint trajectories, shared by the robot and the simulator (ROS-free).

The hardware bridge (``snake_hw_bridge.core.trajectory``) and the simulator
(``snake_sim.core.trajectory_buffer``) both take
``trajectory_msgs/JointTrajectory`` on the interface of
``snake_description.interface``; what one accepts the other must accept, and
what one refuses the other must refuse, with the same reason. Hence, here:

  * :func:`validate_trajectory`: a trajectory is rejected
    (:class:`TrajectoryRejected`, the message is the reason) for more than
    ``MAX_TRAJECTORY_POINTS`` points, duplicate, missing or unknown joint names,
    no points, point counts or row lengths that differ, velocities on some points
    only, a non-finite time, position or velocity (NaN or inf; an empty velocity
    row is "not given", a NaN is not), or times that are negative or not strictly
    increasing;
  * :class:`SetpointLimiter`: what is accepted is limited, not rejected, where it
    reaches the joints: each position inside the description's
    ``joints.position_limit`` (the mechanical stop, rad), each velocity inside
    ``joints.velocity_limit`` (rad/s), and the move from one setpoint to the next at
    most ``velocity_limit x`` the time between them (:func:`step_dt`), so a
    trajectory that starts far from the current pose, or one resumed after a hold,
    is approached at the velocity limit, not jumped to.

Positions beyond the limit and velocities beyond the velocity limit are
clamped rather than refused, as the bridge always did: a gait at its amplitude
touches the limit by design, and the limiter counts every clamp.
Units: s, rad, rad/s. Only NumPy and the standard library.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

# Points one trajectory message may carry. The gait node sends 11 (horizon_points, 0.2 s
# at 50 Hz). Converting a message costs ~25 us a point in rclpy's deserializer, which
# holds the GIL for most of it (measured in the bridge: 10,000 points 255-385 ms, with the
# other threads locked out for up to 170 ms): 100 points (~2.5 ms, half a 200 Hz period)
# is 9x the gait's message and keeps the worst lock-out of the control loop under one
# period.
MAX_TRAJECTORY_POINTS = 100
# s: the step bound of one setpoint is velocity_limit x the time since the last one
# sent, at least one nominal period and at most this long. Why 20 ms: a loop that runs
# slow but steadily down to 50 Hz (the gait's own message rate; the issue measured
# 53-64 Hz) still follows the full 6 rad/s, since its steps are what the joints travel
# between SYNCs. After a stall of any length a setpoint moves at most 6 rad/s x 20 ms
# = 0.12 rad (4 nominal steps at 200 Hz) past the last one: the modules' firmware
# moves a setpoint on with its velocity for only 10 ms, so a joint stalled longer has
# stopped, and a bigger release would be a jump; the rest is caught up at that rate.
STEP_DT_BOUND_S = 0.02


class TrajectoryRejected(ValueError):
    """A trajectory that must not reach the joints; the message is the reason."""


class TooManyPoints(TrajectoryRejected):
    """More than MAX_TRAJECTORY_POINTS points."""


def check_point_count(points: int, maximum: int = MAX_TRAJECTORY_POINTS) -> None:
    """Raise :class:`TooManyPoints` if ``points`` exceeds ``maximum``."""
    if points > maximum:
        raise TooManyPoints(f'{points} points: more than the {maximum} a trajectory may have '
                            f'(the gait node sends 11; split long trajectories)')


def step_dt(elapsed_s: float, nominal_s: float) -> float:
    """s the step bound of a setpoint may use: the time since the last setpoint, at least
    one nominal period, at most max(nominal period, STEP_DT_BOUND_S)."""
    return min(max(elapsed_s, nominal_s), max(nominal_s, STEP_DT_BOUND_S))


def validate_trajectory(joint_names: Sequence[str], times_s: Sequence[float],
                        positions: Sequence[Sequence[float]],
                        velocities: Sequence[Sequence[float]], expected_names: Sequence[str],
                        max_points: int | None = MAX_TRAJECTORY_POINTS
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Check a trajectory and put its joints in ``expected_names`` order.

    joint_names: the message's names (any order, each expected joint once).
    times_s: time_from_start of each point, s. positions: rad, one row a point.
    velocities: rad/s rows, each empty or as long as the names (all empty = not given).
    max_points: more points are rejected (:class:`TooManyPoints`); None: no bound.
    Returns ``(times s (T,), positions rad (T, n), velocities rad/s (T, n) or None)``.
    Raises :class:`TrajectoryRejected` with the reason.
    """
    if max_points is not None:
        check_point_count(len(positions), max_points)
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
    times = np.asarray(times_s, dtype=float).reshape(-1)
    q = np.asarray(positions, dtype=float).reshape(len(times), n)
    dq = np.asarray(velocities, dtype=float).reshape(q.shape) if all(given) else None
    for label, values in (('time_from_start', times), ('positions', q), ('velocities', dq)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))[0])
            raise TrajectoryRejected(f'point {bad}: {label} not finite (NaN or inf)')
    if times[0] < 0 or np.any(np.diff(times) <= 0):
        raise TrajectoryRejected(f'time_from_start must be >= 0 and strictly increasing, '
                                 f'got {times.tolist()}')
    order = [names.index(name) for name in expected]
    return times, q[:, order], None if dq is None else dq[:, order]


@dataclasses.dataclass(frozen=True)
class SetpointLimiter:
    """The description's joint limits applied to a setpoint stream.

    position_limit: rad (symmetric); velocity_limit: rad/s.
    """
    position_limit: float
    velocity_limit: float

    @classmethod
    def from_description(cls, description) -> SetpointLimiter:
        return cls(description.limits.position, description.limits.velocity)

    def apply(self, q: np.ndarray, dq: np.ndarray, previous_q: np.ndarray | None,
              dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """(q, dq, clamped): positions inside the limit and at most ``velocity_limit*dt``
        from ``previous_q``; velocities inside the limit, zero where the position limit
        stopped a joint, and where the step bound moved it the slew velocity, or on the
        last step of a slew the velocity that reaches ``q`` in one more ``dt``: a drive
        moves its reference on with the velocity setpoint until the next one arrives
        (interpolated position mode), so a full slew velocity there carries the joint
        past ``q`` (by 0.3 rad at 6 rad/s and a 50 ms interpolation horizon)."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        beyond = np.abs(q) > self.position_limit
        limited_q = np.clip(q, -self.position_limit, self.position_limit)
        limited_dq = np.where(beyond, 0.0, np.clip(dq, -self.velocity_limit, self.velocity_limit))
        slewing = np.zeros(q.shape, bool)
        if previous_q is not None:
            max_step = self.velocity_limit * dt
            slewing = np.abs(limited_q - previous_q) > max_step
            direction = np.sign(limited_q - previous_q)
            stepped_q = previous_q + direction * max_step
            remaining = np.abs(limited_q - stepped_q)     # rad still to go after this step
            slew_dq = direction * np.minimum(self.velocity_limit, remaining / dt)
            limited_q = np.where(slewing, stepped_q, limited_q)
            limited_dq = np.where(slewing, slew_dq, limited_dq)
        clamped = bool(np.any(beyond | slewing) or np.any(np.abs(dq) > self.velocity_limit))
        return limited_q, limited_dq, clamped
