"""How a joint trajectory is sampled between its points: one rule for the simulator's
reference and the bridge's setpoints (ROS-free, NumPy).

Between two points that both carry velocities: cubic Hermite (position and velocity
continuous, as ros2_control's joint_trajectory_controller does), so the setpoints
follow the motion between points instead of cutting its chords, and a gap left by a
lost message follows the motion too. Otherwise linear in position, the velocity
interpolated between the points' own, a point without velocities taking the slope of
the positions there (:func:`with_slopes`). Outside the points, the end values (what a
caller does after the last point, holding, is its own).

Hand-written: scipy's CubicHermiteSpline would be built anew for every trajectory
message and every few samples; the basis is four polynomials.
"""
from __future__ import annotations

import numpy as np


def with_slopes(times, positions, velocities) -> tuple[np.ndarray, np.ndarray]:
    """(velocities rad/s (T, n) with every row that has a NaN replaced by the slope of
    the positions there, given (T,) bool: the row came with the point).

    times s (T,) increasing; positions rad (T, n); velocities rad/s (T, n), NaN where a
    point has none, or None for none at all.
    """
    q = np.asarray(positions, dtype=float)
    dq = np.full_like(q, np.nan) if velocities is None else np.asarray(velocities, dtype=float)
    missing = ~np.all(np.isfinite(dq), axis=1)
    if np.any(missing):
        slope = np.gradient(q, np.asarray(times, dtype=float), axis=0) if len(q) > 1 \
            else np.zeros_like(q)
        dq = np.where(missing[:, None], slope, dq)
    return dq, ~missing


def interpolate(times, positions, velocities, given, at) -> tuple[np.ndarray, np.ndarray]:
    """(q rad, dq rad/s), shape (K, n), at the instants ``at`` s (K,) (see the module doc).

    times s (T,) strictly increasing; positions rad and velocities rad/s (T, n), the
    velocities complete (:func:`with_slopes`); given (T,) bool.
    """
    times, at = np.asarray(times, dtype=float), np.asarray(at, dtype=float)
    positions, velocities = np.asarray(positions, dtype=float), np.asarray(velocities, dtype=float)
    if len(times) == 1:
        return (np.repeat(positions, len(at), axis=0), np.repeat(velocities, len(at), axis=0))
    i = np.clip(np.searchsorted(times, at, side='right') - 1, 0, len(times) - 2)
    h = (times[i + 1] - times[i])[:, None]
    u = np.clip((at[:, None] - times[i][:, None]) / h, 0.0, 1.0)
    q0, q1 = positions[i], positions[i + 1]
    v0, v1 = velocities[i], velocities[i + 1]
    linear_q = q0 + u * (q1 - q0)
    linear_dq = v0 + u * (v1 - v0)
    u2, u3 = u * u, u * u * u
    hermite_q = ((2 * u3 - 3 * u2 + 1) * q0 + (u3 - 2 * u2 + u) * h * v0
                 + (-2 * u3 + 3 * u2) * q1 + (u3 - u2) * h * v1)
    hermite_dq = ((6 * u2 - 6 * u) * (q0 - q1) / h + (3 * u2 - 4 * u + 1) * v0
                  + (3 * u2 - 2 * u) * v1)
    cubic = (np.asarray(given)[i] & np.asarray(given)[i + 1])[:, None]
    return np.where(cubic, hermite_q, linear_q), np.where(cubic, hermite_dq, linear_dq)


def followed_points(messages) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points a controller follows from a sequence of trajectories, ``(times (T,),
    positions rad (T, n), velocities rad/s (T, n), NaN where a point had none)``.

    messages: ``(times (P,), positions (P, n), velocities (P, n) or None)`` with times on
    one clock (any unit, absolute), in the order of their first points. Each message
    replaces what came before from its first point on (the earlier points stay), as the
    simulator's trajectory buffer and ros2_control's joint_trajectory_controller take a
    new trajectory: so a message contributes its points before the next one's first.
    """
    kept = []
    for k, (times, positions, velocities) in enumerate(messages):
        times = np.asarray(times)
        if k + 1 < len(messages):
            keep = times < np.asarray(messages[k + 1][0])[0]
            times, positions = times[keep], np.asarray(positions, dtype=float)[keep]
            velocities = None if velocities is None else np.asarray(velocities, dtype=float)[keep]
        positions = np.asarray(positions, dtype=float)
        if len(times):
            kept.append((times, positions, np.full_like(positions, np.nan) if velocities is None
                         else np.asarray(velocities, dtype=float)))
    if not kept:
        return np.empty(0), np.empty((0, 0)), np.empty((0, 0))
    times, positions, velocities = (np.concatenate([part[i] for part in kept]) for i in range(3))
    # A point not after every earlier one (a message's clock went back) is dropped.
    later = np.r_[True, times[1:] > np.maximum.accumulate(times)[:-1]]
    return times[later], positions[later], velocities[later]


def sample_followed(times, positions, velocities, at) -> np.ndarray:
    """Positions rad (K, n) of :func:`followed_points`'s output at ``at`` (K,), on the
    same clock as float seconds: the sampling rule of this module (cubic Hermite where
    both points carry velocities), NaN outside the points' span."""
    at = np.asarray(at, dtype=float)
    times = np.asarray(times, dtype=float)
    filled, given = with_slopes(times, positions, velocities)
    q, _ = interpolate(times, positions, filled, given, at)
    q[(at < times[0]) | (at > times[-1])] = np.nan
    return q
