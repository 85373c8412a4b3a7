"""The one module of snake_sim that knows ROS message types.

Converts the dynamics core's state and the trajectory buffer's input to and
from messages; ``sim_node`` calls only these functions. Times on the sim's
timeline are float seconds since reset; a message stamp is
``epoch_ns + t * 1e9`` (see :class:`SimClock`).
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from snake_description import interface
from snake_description.conversions import (
    duration_to_seconds,
    planar_odometry,
    status_to_diagnostics,
    yaw_quaternion,
)

from .core.stepper import SnakeState

MARKER_HEIGHT_M = 0.04
LINK_COLOR = ColorRGBA(r=0.1, g=0.6, b=0.2, a=1.0)
HEAD_COLOR = ColorRGBA(r=0.9, g=0.6, b=0.1, a=1.0)


class SimClock:
    """Maps sim time (s since reset) to stamps: ``epoch_ns`` is the stamp of t = 0.

    Without ``/clock`` the epoch follows the wall clock (:meth:`anchor`, each
    time the pacer re-anchors), so the stamps match other nodes' clocks; with
    ``/clock`` it is 0 and the stamps are the sim time itself (``use_sim_time``
    for everyone else).
    """

    def __init__(self, epoch_ns: int = 0):
        self.epoch_ns = int(epoch_ns)

    def anchor(self, wall_ns: int, t_s: float) -> None:
        """Let sim time ``t_s`` be stamped ``wall_ns``."""
        self.epoch_ns = int(wall_ns) - int(round(t_s * 1e9))

    def stamp_ns(self, t_s: float) -> int:
        return self.epoch_ns + int(round(t_s * 1e9))

    def seconds(self, stamp_ns: int) -> float:
        """Sim time (s) of a stamp in ns."""
        return (stamp_ns - self.epoch_ns) * 1e-9

    def stamp(self, t_s: float) -> Time:
        ns = self.stamp_ns(t_s)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def trajectory_arrays(msg: JointTrajectory):
    """(joint names, time_from_start s (P,), position rows rad, velocity rows rad/s).

    Rows keep their lengths as sent (an empty velocity row: not given), so the
    buffer's validation (the bridge's rule) can reject a wrong-length or non-finite
    point with its reason.
    """
    times = [duration_to_seconds(p.time_from_start) for p in msg.points]
    positions = [list(p.positions) for p in msg.points]
    velocities = [list(p.velocities) for p in msg.points]
    return list(msg.joint_names), times, positions, velocities


def joint_state(state: SnakeState, joint_names, stamp: Time, interval_means=None) -> JointState:
    """Joint angles rad, velocities rad/s and servo torques N*m, tail to head.

    interval_means: (velocities, efforts) averaged over the interval since the previous
    message, published instead of the state's instants (what the robot's modules report,
    :mod:`snake_description.interval_means`)."""
    velocity, effort = interval_means or (state.joint_velocities, state.joint_efforts)
    return JointState(header=_header(stamp, ''), name=list(joint_names),
                      position=state.joint_positions.tolist(),
                      velocity=np.asarray(velocity).tolist(), effort=np.asarray(effort).tolist())


def odometry(state: SnakeState, stamp: Time) -> Odometry:
    """REP-105 ``odom -> base_link``: the pose of the URDF's root link in ``odom``.

    ``base_link`` is link 1's tail tip with link 1's yaw (as in the URDF), so the
    pose with the URDF and the joint states places every link; the COM and the body
    heading follow from them (``snake_energy.core.body_com_and_heading``), as they
    do from a motion-capture pose of the base link on the robot. The twist is that
    frame's, expressed in the child frame (nav_msgs/Odometry): m/s and rad/s.
    """
    return planar_odometry(state.base_pose, state.base_velocity, stamp)


def body_markers(state: SnakeState, link_length: float, link_width: float,
                 stamp: Time) -> MarkerArray:
    """One box per link at its CM in ``odom`` (the head's in another colour)."""
    markers = MarkerArray()
    n = len(state.link_poses)
    for k, (x, y, theta) in enumerate(np.asarray(state.link_poses)):
        marker = Marker(header=_header(stamp, interface.ODOM_FRAME), ns='snake_links', id=k,
                        type=Marker.CUBE, action=Marker.ADD,
                        color=HEAD_COLOR if k == n - 1 else LINK_COLOR)
        marker.pose.position.x, marker.pose.position.y = float(x), float(y)
        marker.pose.position.z = MARKER_HEIGHT_M / 2.0
        marker.pose.orientation = yaw_quaternion(float(theta))
        marker.scale.x, marker.scale.y, marker.scale.z = link_length, link_width, MARKER_HEIGHT_M
        markers.markers.append(marker)
    return markers


def clock(stamp: Time) -> Clock:
    return Clock(clock=stamp)


def diagnostics(name: str, level: bytes, message: str, values: dict, stamp: Time):
    """The sim's status as a one-status DiagnosticArray (hardware id 'simulation')."""
    return status_to_diagnostics(name, 'simulation', level, message, values, stamp)


def _header(stamp: Time, frame_id: str) -> Header:
    return Header(stamp=stamp, frame_id=frame_id)
