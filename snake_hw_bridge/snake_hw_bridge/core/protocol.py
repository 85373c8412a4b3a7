"""The modules' CAN protocol: the DBC file, its frame ids, the timeouts, and a codec.

The layout of every frame lives in ``dbc/snake_modules.dbc`` and is encoded and
decoded by cantools; nothing here packs bits. Classic CAN 2.0A, 11-bit ids,
1 Mbit/s, little-endian signals, SI units. Id scheme (``n`` = CAN node id of a
module, from the description's ``can.node_ids``, tail to head)::

    0x000          ESTOP           host -> all   highest priority
    0x010          ENABLE          host -> all
    0x080          SYNC            host -> all   once per control cycle
    0x090          HOST_HEARTBEAT  host -> all   every HEARTBEAT_PERIOD_S
    0x101..0x104   SETPOINT_Jj_Jk  host -> all   two joints a frame, once per cycle
    0x180 + n      FEEDBACK_n      module n      answer to each SYNC
    0x280 + n      STATUS_n        module n      every STATUS_PERIOD_S and on a STATE change

Module ``k`` (1-based, tail to head) carries the servo of ``joint_k`` for
``k <= n_joints``; the head module has no joint servo and sends STATUS only.
The vcan tests import the constants below instead of retyping them.
"""
from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import Union

import can
import cantools
import numpy as np

DBC_PATH = Path(__file__).resolve().parent.parent / 'dbc' / 'snake_modules.dbc'
BITRATE_BPS = 1_000_000        # bit/s, the rate the bus-load budget is written for

ESTOP_ID = 0x000
ENABLE_ID = 0x010
SYNC_ID = 0x080
HEARTBEAT_ID = 0x090
SETPOINT_IDS = (0x101, 0x102, 0x103, 0x104)
FEEDBACK_BASE_ID = 0x180
STATUS_BASE_ID = 0x280

# Host side.
HEARTBEAT_PERIOD_S = 0.02      # s, host heartbeat period (send_periodic / kernel BCM)
ESTOP_REPEAT_PERIOD_S = 0.1    # s, the ESTOP frame is repeated while latched
DEFAULT_CONTROL_RATE_HZ = 200.0
DEFAULT_COMMAND_TIMEOUT_S = 0.5    # s without a trajectory -> hold pose
DEFAULT_DISABLE_TIMEOUT_S = 2.0    # s without a trajectory -> disable the modules
DEFAULT_FEEDBACK_TIMEOUT_CYCLES = 10   # control cycles without FEEDBACK -> module stale
DEFAULT_STATUS_TIMEOUT_S = 0.5     # s without STATUS from a module without servo -> stale
# Module firmware side.
FIRMWARE_WATCHDOG_TIMEOUT_S = 0.1  # s without a heartbeat -> the module stops itself
STATUS_PERIOD_S = 0.1              # s, STATUS_n period
EMULATOR_TICK_PERIOD_S = 0.01      # s, the emulator checks its watchdog this often
# Upper bound on "bridge killed -> every module stopped": the last heartbeat can
# be one period old, then the watchdog timeout, then one emulator tick.
WATCHDOG_STOP_BOUND_S = HEARTBEAT_PERIOD_S + FIRMWARE_WATCHDOG_TIMEOUT_S + EMULATOR_TICK_PERIOD_S


def feedback_id(node_id: int) -> int:
    return FEEDBACK_BASE_ID + node_id


def status_id(node_id: int) -> int:
    return STATUS_BASE_ID + node_id


class ModuleState(enum.IntEnum):
    """FEEDBACK_n.STATE and STATUS_n.STATE."""
    DISABLED = 0
    ENABLED = 1
    ESTOP = 2
    WATCHDOG_STOP = 3
    FAULT = 4


class HostState(enum.IntEnum):
    """HOST_HEARTBEAT.HOST_STATE (informational for bus monitors)."""
    DISABLED = 0
    ENABLED = 1
    ESTOP = 2
    FAULT = 3


class FaultCode(enum.IntEnum):
    """STATUS_n.FAULT_CODE."""
    NONE = 0
    OVERCURRENT = 1
    OVERTEMPERATURE = 2
    UNDERVOLTAGE = 3
    ENCODER = 4


class EstopSource(enum.IntEnum):
    OPERATOR = 0
    BRIDGE_FAULT = 1


class FrameErrorKind(enum.Enum):
    UNKNOWN_ID = 'unknown_id'
    WRONG_LENGTH = 'wrong_length'
    OUT_OF_RANGE = 'out_of_range'
    BAD_FORMAT = 'bad_format'      # extended id, remote or CAN FD frame
    IMPLAUSIBLE = 'implausible'    # decodes, but no module could have sent it (FeedbackBounds)


class FrameError(ValueError):
    """A received frame that is not a valid frame of the DBC; ``kind`` says why."""

    def __init__(self, kind: FrameErrorKind, message: str):
        super().__init__(message)
        self.kind = kind


# FEEDBACK plausibility (FeedbackBounds). A joint can sit a little past its stop
# (compliance, encoder offset, the stop's own give), and its speed can exceed the
# commanded limit under load (a falling link, the PD law's overshoot), but not by
# these margins: a frame beyond them is noise that happened to pass the DBC ranges.
FEEDBACK_POSITION_MARGIN_RAD = 0.1     # rad beyond the description's position_limit
FEEDBACK_VELOCITY_FACTOR = 2.0         # x the description's velocity_limit


class ProtocolError(ValueError):
    """The DBC and the robot description do not fit together."""


@dataclasses.dataclass(frozen=True)
class Feedback:
    node_id: int
    position: float     # rad
    velocity: float     # rad/s
    torque: float       # N*m
    state: ModuleState
    sync_echo: int      # SYNC_COUNTER this frame answers


@dataclasses.dataclass(frozen=True)
class Status:
    node_id: int
    bus_voltage: float  # V
    temperature: float  # degC
    fault_code: FaultCode
    state: ModuleState


@dataclasses.dataclass(frozen=True)
class Setpoints:
    joints: dict        # joint number (1-based) -> (position rad, velocity rad/s)


@dataclasses.dataclass(frozen=True)
class Sync:
    counter: int


@dataclasses.dataclass(frozen=True)
class Heartbeat:
    host_state: HostState


@dataclasses.dataclass(frozen=True)
class Enable:
    on: bool


@dataclasses.dataclass(frozen=True)
class Estop:
    source: EstopSource


@dataclasses.dataclass(frozen=True)
class FeedbackBounds:
    """What a real module can report in FEEDBACK; the DBC's ranges are wider.

    position_rad: |POSITION| bound, the mechanical stop (description
    ``joints.position_limit``) plus FEEDBACK_POSITION_MARGIN_RAD. velocity_rad_s:
    |VELOCITY| bound, FEEDBACK_VELOCITY_FACTOR x ``joints.velocity_limit``.
    """
    position_rad: float
    velocity_rad_s: float

    @classmethod
    def for_limits(cls, position_limit: float, velocity_limit: float) -> FeedbackBounds:
        return cls(position_limit + FEEDBACK_POSITION_MARGIN_RAD,
                   FEEDBACK_VELOCITY_FACTOR * velocity_limit)

    def check(self, feedback: Feedback, last_sync: int, syncs_sent: int, window: int) -> None:
        """Raise FrameError(IMPLAUSIBLE) unless ``feedback`` could be a module's answer.

        last_sync: SYNC_COUNTER of the last SYNC sent (-1 before the first);
        syncs_sent: SYNCs sent so far; window: how many SYNCs back an answer may be
        (the answered SYNC must be one of the last ``window`` + 1 sent).
        """
        name = f'FEEDBACK_{feedback.node_id}'
        if abs(feedback.position) > self.position_rad:
            raise FrameError(FrameErrorKind.IMPLAUSIBLE,
                             f'{name}: POSITION {feedback.position:.4f} rad beyond the stop '
                             f'+-{self.position_rad:.4f} rad')
        if abs(feedback.velocity) > self.velocity_rad_s:
            raise FrameError(FrameErrorKind.IMPLAUSIBLE,
                             f'{name}: VELOCITY {feedback.velocity:.3f} rad/s beyond '
                             f'+-{self.velocity_rad_s:.3f} rad/s')
        lag = (last_sync - feedback.sync_echo) % 256
        if last_sync < 0 or lag > min(window, syncs_sent - 1, 255):
            raise FrameError(FrameErrorKind.IMPLAUSIBLE,
                             f'{name}: SYNC_ECHO {feedback.sync_echo} answers no SYNC sent '
                             f'recently (last {last_sync})')


Decoded = Union[Feedback, Status, Setpoints, Sync, Heartbeat, Enable, Estop]


def load_database(path: str | Path = DBC_PATH) -> cantools.database.can.Database:
    """The DBC, parsed strictly (overlapping signals or bad lengths are errors)."""
    return cantools.database.load_file(str(path), database_format='dbc', strict=True)


class Protocol:
    """Encode and decode the modules' frames for one robot description.

    node_ids: CAN node id of each module, tail to head (description ``can.node_ids``).
    n_joints: joints; module ``k`` (1-based) carries ``joint_k`` for k <= n_joints.
    position_limit, velocity_limit: rad, rad/s; must fit the DBC's signal ranges.
    """

    def __init__(self, node_ids, n_joints: int, position_limit: float, velocity_limit: float,
                 database: cantools.database.can.Database | None = None):
        self.db = load_database() if database is None else database
        self.node_ids = tuple(node_ids)
        self.n_joints = n_joints
        if n_joints > len(self.node_ids):
            raise ProtocolError(f'{n_joints} joints but only {len(self.node_ids)} modules')
        self._estop = self._message(ESTOP_ID, 'ESTOP')
        self._enable = self._message(ENABLE_ID, 'ENABLE')
        self._sync = self._message(SYNC_ID, 'SYNC')
        self._heartbeat = self._message(HEARTBEAT_ID, 'HOST_HEARTBEAT')
        self.feedback_messages = {n: self._message(feedback_id(n), f'FEEDBACK_{n}')
                                  for n in self.servo_node_ids}
        self.status_messages = {n: self._message(status_id(n), f'STATUS_{n}')
                                for n in self.node_ids}
        self.setpoint_messages, self._setpoint_joints = self._setpoint_layout()
        self._check_range('JOINT_1_POSITION', self.setpoint_messages[0], position_limit)
        self._check_range('JOINT_1_VELOCITY', self.setpoint_messages[0], velocity_limit)
        self._parsers = {ESTOP_ID: self._parse_estop, ENABLE_ID: self._parse_enable,
                         SYNC_ID: self._parse_sync, HEARTBEAT_ID: self._parse_heartbeat}
        for message in self.setpoint_messages:
            self._parsers[message.frame_id] = self._parse_setpoints
        for message in self.feedback_messages.values():
            self._parsers[message.frame_id] = self._parse_feedback
        for message in self.status_messages.values():
            self._parsers[message.frame_id] = self._parse_status
        self._node_of_id = {feedback_id(n): n for n in self.servo_node_ids}
        self._node_of_id.update({status_id(n): n for n in self.node_ids})

    @classmethod
    def for_description(cls, description, database=None) -> Protocol:
        return cls(description.can.node_ids, description.n_joints,
                   description.limits.position, description.limits.velocity, database)

    @property
    def servo_node_ids(self) -> tuple[int, ...]:
        """Node ids of the modules carrying joint_1..joint_n, in joint order."""
        return self.node_ids[:self.n_joints]

    def used_messages(self) -> list:
        """The DBC messages this robot sends (a DBC may list unused node ids)."""
        return [self._estop, self._enable, self._sync, self._heartbeat, *self.setpoint_messages,
                *self.feedback_messages.values(), *self.status_messages.values()]

    def _message(self, frame_id: int, name: str):
        try:
            message = self.db.get_message_by_frame_id(frame_id)
        except KeyError:
            raise ProtocolError(f'DBC has no frame 0x{frame_id:03X} ({name})') from None
        if message.name != name or message.is_extended_frame:
            raise ProtocolError(f'DBC frame 0x{frame_id:03X} is {message.name}, expected a '
                                f'standard-id frame {name}')
        return message

    def _setpoint_layout(self):
        """SETPOINT frames and, for each, the joints whose signals it carries."""
        messages, joints_of = [], {}
        seen = []
        for frame_id in SETPOINT_IDS:
            message = self.db.get_message_by_frame_id(frame_id)
            joints = sorted({int(s.name.split('_')[1]) for s in message.signals})
            messages.append(message)
            joints_of[frame_id] = [j for j in joints if j <= self.n_joints]
            seen += joints
        if sorted(seen) != list(range(1, len(seen) + 1)) or len(seen) < self.n_joints:
            raise ProtocolError(f'SETPOINT frames carry joints {sorted(seen)}; '
                                f'need each of 1..{self.n_joints} once')
        return messages, joints_of

    @staticmethod
    def _check_range(signal_name: str, message, limit: float) -> None:
        signal = message.get_signal_by_name(signal_name)
        if limit > signal.maximum or -limit < signal.minimum:
            raise ProtocolError(f'limit {limit} does not fit {message.name}.{signal_name} '
                                f'[{signal.minimum}, {signal.maximum}]')

    # -- host -> modules ------------------------------------------------------------------
    @staticmethod
    def _frame(message, values: dict, strict: bool = True) -> can.Message:
        return can.Message(arbitration_id=message.frame_id, is_extended_id=False,
                           data=message.encode(values, strict=strict))

    def setpoint_frames(self, positions, velocities) -> list[can.Message]:
        """SETPOINT frames for joint positions (rad) and velocities (rad/s), joint order.

        Joints the DBC has slots for but the robot lacks are sent as 0.
        """
        positions, velocities = np.asarray(positions, float), np.asarray(velocities, float)
        frames = []
        for message in self.setpoint_messages:
            values = {s.name: 0.0 for s in message.signals}
            for j in self._setpoint_joints[message.frame_id]:
                values[f'JOINT_{j}_POSITION'] = float(positions[j - 1])
                values[f'JOINT_{j}_VELOCITY'] = float(velocities[j - 1])
            frames.append(self._frame(message, values))
        return frames

    def sync_frame(self, counter: int) -> can.Message:
        return self._frame(self._sync, {'SYNC_COUNTER': counter % 256})

    def heartbeat_frame(self, host_state: HostState) -> can.Message:
        return self._frame(self._heartbeat, {'HOST_STATE': int(host_state)})

    def enable_frame(self, on: bool) -> can.Message:
        return self._frame(self._enable, {'ENABLE_COMMAND': int(bool(on))})

    def estop_frame(self, source: EstopSource = EstopSource.OPERATOR) -> can.Message:
        return self._frame(self._estop, {'ESTOP_SOURCE': int(source)})

    # -- modules -> host ------------------------------------------------------------------
    def feedback_frame(self, node_id: int, position: float, velocity: float, torque: float,
                       state: ModuleState, sync_echo: int, strict: bool = True) -> can.Message:
        """FEEDBACK_n; ``strict=False`` lets the emulator send out-of-range values."""
        values = {'POSITION': position, 'VELOCITY': velocity, 'TORQUE': torque,
                  'STATE': int(state), 'SYNC_ECHO': sync_echo % 256}
        return self._frame(self.feedback_messages[node_id], values, strict)

    def status_frame(self, node_id: int, bus_voltage: float, temperature: float,
                     fault_code: FaultCode, state: ModuleState) -> can.Message:
        values = {'BUS_VOLTAGE': bus_voltage, 'TEMPERATURE': temperature,
                  'FAULT_CODE': int(fault_code), 'STATE': int(state)}
        return self._frame(self.status_messages[node_id], values)

    # -- decoding -------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Decoded:
        """A received frame as a typed record; raises :class:`FrameError` if invalid.

        Checks id, format, exact length, and every signal against its DBC range
        and value table.
        """
        if msg.is_extended_id or msg.is_remote_frame or msg.is_fd:
            raise FrameError(FrameErrorKind.BAD_FORMAT,
                             f'unexpected frame format (id 0x{msg.arbitration_id:X}, '
                             f'extended={msg.is_extended_id}, remote={msg.is_remote_frame})')
        parser = self._parsers.get(msg.arbitration_id)
        if parser is None:
            raise FrameError(FrameErrorKind.UNKNOWN_ID, f'unknown id 0x{msg.arbitration_id:03X}')
        message = self.db.get_message_by_frame_id(msg.arbitration_id)
        data = bytes(msg.data)
        if len(data) != message.length:
            raise FrameError(FrameErrorKind.WRONG_LENGTH, f'{message.name}: {len(data)} bytes, '
                             f'expected {message.length}')
        values = message.decode(data, decode_choices=False, scaling=True,
                                allow_truncated=False, allow_excess=False)
        try:
            # cantools range-checks only when encoding; re-encoding strictly applies the
            # DBC's minimum/maximum and value tables to what we received.
            message.encode(values, strict=True)
        except cantools.database.EncodeError as exc:
            raise FrameError(FrameErrorKind.OUT_OF_RANGE, f'{message.name}: {exc}') from None
        return parser(msg.arbitration_id, values)

    def _parse_estop(self, frame_id, v) -> Estop:
        return Estop(EstopSource(v['ESTOP_SOURCE']))

    def _parse_enable(self, frame_id, v) -> Enable:
        return Enable(bool(v['ENABLE_COMMAND']))

    def _parse_sync(self, frame_id, v) -> Sync:
        return Sync(int(v['SYNC_COUNTER']))

    def _parse_heartbeat(self, frame_id, v) -> Heartbeat:
        return Heartbeat(HostState(v['HOST_STATE']))

    def _parse_setpoints(self, frame_id, v) -> Setpoints:
        return Setpoints({j: (float(v[f'JOINT_{j}_POSITION']), float(v[f'JOINT_{j}_VELOCITY']))
                          for j in self._setpoint_joints[frame_id]})

    def _parse_feedback(self, frame_id, v) -> Feedback:
        return Feedback(self._node_of_id[frame_id], float(v['POSITION']), float(v['VELOCITY']),
                        float(v['TORQUE']), ModuleState(v['STATE']), int(v['SYNC_ECHO']))

    def _parse_status(self, frame_id, v) -> Status:
        return Status(self._node_of_id[frame_id], float(v['BUS_VOLTAGE']),
                      float(v['TEMPERATURE']), FaultCode(v['FAULT_CODE']),
                      ModuleState(v['STATE']))
