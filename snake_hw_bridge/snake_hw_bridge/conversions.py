"""The one module of snake_hw_bridge that knows ROS message types."""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from snake_description.conversions import duration_to_seconds, seconds_to_time, time_to_seconds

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


def trajectory_fields_from_cdr(data: bytes):
    """:func:`trajectory_fields` of a serialized JointTrajectory (the raw subscription's
    bytes); runs on the bridge's intake thread, off the control loop."""
    return trajectory_fields(deserialize_message(data, JointTrajectory))


def trajectory_point_count(data: bytes) -> int:
    """Points of a serialized JointTrajectory, read from its CDR without deserializing it.

    rclpy's deserialization builds a Python object per point (10,000 points: ~0.3 s,
    most of it holding the GIL), so the size is checked before: this reads only the
    length fields of header.frame_id, joint_names and points (XCDR1, either byte order,
    4-byte alignment from the start of the body). ValueError if ``data`` is too short.
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError('not a CDR-encoded message')
    order = 'little' if data[1] == 1 else 'big'

    def u32(offset: int) -> int:
        if offset + 4 > len(data):
            raise ValueError('serialized JointTrajectory ends early')
        return int.from_bytes(data[offset:offset + 4], order)

    def aligned(offset: int) -> int:      # the body starts at 4: offsets align as they are
        return (offset + 3) & ~3

    offset = 4 + 8                                   # header.stamp: sec, nanosec
    offset = aligned(offset + 4 + u32(offset))       # header.frame_id (length with NUL)
    names = u32(offset)
    offset += 4
    for _ in range(names):
        offset = aligned(offset + 4 + u32(offset))   # each joint name
    return u32(offset)                               # points: the sequence length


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
