"""Joint trajectories in, limited setpoints out (ROS-free).

The rule of what is accepted and how setpoints are limited is shared with the
simulator: :mod:`snake_description.trajectory_rules` (validation: names, lengths,
finite values, increasing times, at most ``MAX_TRAJECTORY_POINTS`` points; the
:class:`SetpointLimiter`: positions inside the joint limit, velocities inside the
velocity limit, the step from one setpoint to the next bounded by the velocity
limit over the time since the last one, :func:`step_dt`) and how a trajectory is
sampled between its points, :mod:`snake_description.trajectory_sampling` (cubic
Hermite between points with velocities, else linear). Here, the bridge's own part:
a validated trajectory sampled at the control rate, held after its last point.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from snake_description import trajectory_sampling
from snake_description.trajectory_rules import (  # noqa: F401  (the bridge's names)
    MAX_TRAJECTORY_POINTS,
    STEP_DT_BOUND_S,
    SetpointLimiter,
    TooManyPoints,
    TrajectoryRejected,
    check_point_count,
    step_dt,
    validate_trajectory,
)


@dataclasses.dataclass(frozen=True)
class Trajectory:
    start_s: float             # s (node clock) at which time_from_start = 0
    times_s: np.ndarray        # (T,) s from start, strictly increasing
    positions: np.ndarray      # (T, n_joints) rad, in the description's joint order
    velocities: np.ndarray | None   # (T, n_joints) rad/s, NaN rows not given; None: none
    # the velocities with the positions' slopes where not given, and which were
    _filled: tuple = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, '_filled', trajectory_sampling.with_slopes(
            self.times_s, self.positions, self.velocities))

    def sample(self, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(q rad, dq rad/s) at ``now_s``; before the first point its values (zero velocity
        if it has none), after the last point the last position with zero velocity (the
        trajectory holds); between, the shared rule (cubic Hermite where both points
        carry velocities)."""
        u = now_s - self.start_s
        times = self.times_s
        if u >= times[-1]:
            return self.positions[-1].copy(), np.zeros(self.positions.shape[1])
        velocities, given = self._filled
        if u <= times[0]:
            return self.positions[0].copy(), (velocities[0] if given[0] else
                                              np.zeros_like(self.positions[0])).copy()
        q, dq = trajectory_sampling.interpolate(times, self.positions, velocities, given, [u])
        return q[0], dq[0]


def make_trajectory(joint_names: Sequence[str], times_s: Sequence[float],
                    positions: Sequence[Sequence[float]], velocities: Sequence[Sequence[float]],
                    start_s: float, expected_names: Sequence[str],
                    max_points: int | None = MAX_TRAJECTORY_POINTS) -> Trajectory:
    """Validate a trajectory (:func:`~snake_description.trajectory_rules.validate_trajectory`)
    and put its joints in ``expected_names`` order.

    joint_names: the message's names (any order, each expected joint once).
    times_s: time_from_start of each point, s. positions: rad, one row a point.
    velocities: rad/s rows, each empty or as long as the names (all empty = not given).
    max_points: more points are rejected (:class:`TooManyPoints`); None: no bound.
    Raises :class:`TrajectoryRejected` with the reason.
    """
    times, q, dq = validate_trajectory(joint_names, times_s, positions, velocities,
                                       expected_names, max_points)
    if not np.isfinite(start_s):
        raise TrajectoryRejected(f'start time not finite: {start_s}')
    return Trajectory(float(start_s), times, q, dq)
