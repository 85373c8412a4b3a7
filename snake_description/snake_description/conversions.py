"""ROS message layouts of the stack's interface, to and from plain Python/NumPy.

Every package's nodes translate messages here (times, durations, joint
states, trajectories, odometry, diagnostics), so a message layout lives in one
place next to :mod:`snake_description.interface`, which names the topics.
Moved from ``snake_gait.conversions`` (which re-exports these names).
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from . import interface


def _split_ns(seconds: float) -> tuple[int, int]:
    nanoseconds = int(round(seconds * 1e9))
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


def seconds_to_duration(seconds: float) -> Duration:
    sec, nanosec = _split_ns(seconds)
    return Duration(sec=sec, nanosec=nanosec)


def seconds_to_time(seconds: float) -> Time:
    sec, nanosec = _split_ns(seconds)
    return Time(sec=sec, nanosec=nanosec)


def duration_to_seconds(duration: Duration) -> float:
    return duration.sec + duration.nanosec * 1e-9


def time_to_seconds(stamp: Time) -> float:
    """s; builtin_interfaces Time and Duration share the (sec, nanosec) layout."""
    return duration_to_seconds(stamp)


def trajectory_to_arrays(msg: JointTrajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times s from the header stamp, positions rad (T, n), velocities rad/s (T, n))."""
    times = np.array([duration_to_seconds(p.time_from_start) for p in msg.points])
    positions = np.array([list(p.positions) for p in msg.points], dtype=float)
    velocities = np.array([list(p.velocities) or [math.nan] * len(p.positions)
                           for p in msg.points], dtype=float)
    return times, positions, velocities


def status_to_diagnostics(name: str, hardware_id: str, level: bytes, message: str,
                          values: dict, stamp) -> DiagnosticArray:
    """One DiagnosticStatus (level: DiagnosticStatus.OK/WARN/ERROR) in an array."""
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=str(k), value=_format_value(v)) for k, v in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array


def _format_value(value) -> str:
    # repr: the shortest text that reads back as the same float, so cumulative
    # figures (energies integrated over an hour) keep their resolution.
    if isinstance(value, float):
        return repr(value)
    return str(value)


def joint_state_arrays(msg: JointState, joint_names):
    """(q rad, dq rad/s, tau N*m) in ``joint_names`` order, or None if any is missing."""
    index = {name: k for k, name in enumerate(msg.name)}
    n = len(msg.name)
    if not all(name in index for name in joint_names) or len(msg.velocity) != n \
            or len(msg.effort) != n or len(msg.position) != n:
        return None
    order = [index[name] for name in joint_names]
    return ([msg.position[k] for k in order], [msg.velocity[k] for k in order],
            [msg.effort[k] for k in order])


def odometry_planar_pose(msg: Odometry) -> tuple[float, float, float]:
    """(x m, y m, yaw rad) of an Odometry pose; yaw from the quaternion (z-axis part)."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    yaw = math.atan2(2.0 * (o.w * o.z + o.x * o.y), 1.0 - 2.0 * (o.y * o.y + o.z * o.z))
    return p.x, p.y, yaw


def yaw_quaternion(yaw: float) -> Quaternion:
    """Rotation by ``yaw`` rad about z (hand-written: tf_transformations is not on PyPI)."""
    return Quaternion(z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def planar_odometry(pose, velocity, stamp: Time) -> Odometry:
    """REP-105 ``odom -> base_link`` of a body moving in the plane.

    pose: (x m, y m, yaw rad) of ``base_link`` in ``odom``; velocity: (vx m/s, vy m/s,
    yaw rate rad/s) of that frame, expressed in ``odom``. The message's twist is in the
    child frame, as nav_msgs/Odometry defines it.
    """
    msg = Odometry(child_frame_id=interface.BASE_FRAME)
    msg.header.stamp, msg.header.frame_id = stamp, interface.ODOM_FRAME
    x, y, yaw = (float(v) for v in pose)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation = yaw_quaternion(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy, yaw_rate = (float(v) for v in velocity)
    msg.twist.twist.linear.x = c * vx + s * vy
    msg.twist.twist.linear.y = -s * vx + c * vy
    msg.twist.twist.angular.z = yaw_rate
    return msg
