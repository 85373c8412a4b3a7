"""The one module of snake_hw_bridge that knows ROS message types."""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from snake_gait.conversions import duration_to_seconds, seconds_to_time, time_to_seconds

from .core.bridge import JointStateSample
from .core.diagnostics import DiagnosticItem


def trajectory_fields(msg: JointTrajectory):
    """(joint names, times s, positions rad rows, velocities rad/s rows, stamp s or None).

    Rows keep their lengths as sent, so the core can reject a wrong-length point;
    a zero header stamp (None) means "start now".
    """
    times = [duration_to_seconds(p.time_from_start) for p in msg.points]
    positions = [list(p.positions) for p in msg.points]
    velocities = [list(p.velocities) for p in msg.points]
    stamp = time_to_seconds(msg.header.stamp)
    return list(msg.joint_names), times, positions, velocities, (stamp or None)


def joint_state_msg(sample: JointStateSample, joint_names, stamp_s: float) -> JointState:
    """Positions rad, velocities rad/s, efforts N*m; NaN for a joint never heard from."""
    msg = JointState()
    msg.header.stamp = seconds_to_time(stamp_s)
    msg.name = list(joint_names)
    msg.position = sample.positions.tolist()
    msg.velocity = sample.velocities.tolist()
    msg.effort = sample.efforts.tolist()
    return msg


def diagnostics_msg(items: list[DiagnosticItem], prefix: str, stamp_s: float) -> DiagnosticArray:
    """Each item as a DiagnosticStatus named ``'<prefix>: <item name>'``."""
    array = DiagnosticArray()
    array.header.stamp = seconds_to_time(stamp_s)
    array.status = [DiagnosticStatus(level=bytes([int(item.level)]), name=f'{prefix}: {item.name}',
                                     message=item.message, hardware_id=item.hardware_id,
                                     values=[KeyValue(key=k, value=v) for k, v in item.values])
                    for item in items]
    return array
