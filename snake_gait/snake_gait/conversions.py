"""The gait's own message conversions (trajectories from gait samples, /cmd_vel).

The interface's shared layouts (times, joint states, trajectories to arrays,
odometry, diagnostics) are :mod:`snake_description.conversions`; they are
re-exported here for the scripts that imported them from this module.
"""
from __future__ import annotations

from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.conversions import (  # noqa: F401  (re-exported)
    duration_to_seconds,
    joint_state_arrays,
    odometry_planar_pose,
    seconds_to_duration,
    seconds_to_time,
    status_to_diagnostics,
    time_to_seconds,
    trajectory_to_arrays,
)

from .core.ramps import GaitSample


def sample_to_trajectory(sample: GaitSample, joint_names, stamp) -> JointTrajectory:
    """A GaitSample (rad, rad/s, rad/s^2 over ``sample.times`` s) as a JointTrajectory.

    ``stamp`` (builtin_interfaces/Time) is the time the first point refers to;
    ``time_from_start`` of each point is measured from it.
    """
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(joint_names)
    for k, t in enumerate(sample.times):
        msg.points.append(JointTrajectoryPoint(
            positions=sample.q[k].tolist(), velocities=sample.dq[k].tolist(),
            accelerations=sample.ddq[k].tolist(), time_from_start=seconds_to_duration(float(t))))
    return msg


def twist_to_command(msg) -> tuple[float, float]:
    """geometry_msgs/Twist -> (forward speed m/s along +x, yaw rate rad/s CCW)."""
    return float(msg.linear.x), float(msg.angular.z)


def ground_estimate_values(msg) -> tuple[float, ...] | None:
    """The terrain estimator's std_msgs/Float64MultiArray as the values of
    ``interface.TERRAIN_FRICTION_LAYOUT`` (C_T 1/s, C_N 1/s, their relative standard
    deviations, R^2), or None when its layout label or length is not that."""
    columns = interface.TERRAIN_FRICTION_LAYOUT
    label = msg.layout.dim[0].label if msg.layout.dim else ''
    if label != ','.join(columns) or len(msg.data) != len(columns):
        return None
    return tuple(float(value) for value in msg.data)


def is_coulomb_estimate(msg) -> bool:
    """The terrain estimator's Coulomb estimate (``interface.TERRAIN_COULOMB_LAYOUT``): the
    gait map is for viscous grounds, so efficient mode leaves it alone."""
    return bool(msg.layout.dim) and msg.layout.dim[0].label == ','.join(
        interface.TERRAIN_COULOMB_LAYOUT)
