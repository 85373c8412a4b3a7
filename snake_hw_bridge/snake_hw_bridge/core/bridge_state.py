"""What the CAN bridge knows (ROS-free): its state, its settings, each module's track
and the joint-state samples it makes of them. :mod:`.bridge` changes them;
:mod:`.bridge_diagnostics` reports them.
"""
from __future__ import annotations

import collections
import dataclasses
import enum
import math

import numpy as np

from . import protocol as proto


class BridgeState(enum.Enum):
    DISABLED = 'disabled'
    ENABLED = 'enabled'
    HOLDING = 'holding'
    ESTOP = 'estop'
    FAULT = 'fault'


MOVING = (BridgeState.ENABLED, BridgeState.HOLDING)
# A FEEDBACK answering a SYNC more than this many cycles old is late. One cycle is
# normal (answers are read at the next cycle); two happen when a loaded host runs
# two cycles back to back.
LATE_FEEDBACK_CYCLES = 2
FAULT_TEXT = {proto.FaultCode.OVERCURRENT: 'motor over-current',
              proto.FaultCode.OVERTEMPERATURE: 'over-temperature',
              proto.FaultCode.UNDERVOLTAGE: 'bus under-voltage',
              proto.FaultCode.ENCODER: 'encoder failure'}


@dataclasses.dataclass(frozen=True)
class BridgeSettings:
    """Timing and behaviour; see protocol.py for the defaults' reasons."""
    control_rate_hz: float = proto.DEFAULT_CONTROL_RATE_HZ
    command_timeout_s: float = proto.DEFAULT_COMMAND_TIMEOUT_S
    disable_timeout_s: float = proto.DEFAULT_DISABLE_TIMEOUT_S
    feedback_timeout_cycles: int = proto.DEFAULT_FEEDBACK_TIMEOUT_CYCLES
    status_timeout_s: float = proto.DEFAULT_STATUS_TIMEOUT_S
    auto_enable: bool = True          # the first valid trajectory enables the modules
    rx_queue_size: int = 1024         # frames buffered between Notifier and control loop

    def __post_init__(self):
        for name in ('control_rate_hz', 'command_timeout_s', 'disable_timeout_s',
                     'status_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive finite number, got {value!r}')
        if self.disable_timeout_s <= self.command_timeout_s:
            raise ValueError(f'disable_timeout_s ({self.disable_timeout_s}) must be greater '
                             f'than command_timeout_s ({self.command_timeout_s})')
        if self.feedback_timeout_cycles < 1:
            raise ValueError(f'feedback_timeout_cycles must be >= 1, got '
                             f'{self.feedback_timeout_cycles}')
        if self.rx_queue_size < 1:
            raise ValueError(f'rx_queue_size must be >= 1, got {self.rx_queue_size}')

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz


# FEEDBACK records kept per module, by the SYNC they answer: answers may come that many
# SYNCs late (a loaded emulator or bus) and still make a set; a silent module holds the
# sets back that long (80 ms at 200 Hz) before the latest of each is published instead.
RECENT_FEEDBACK = 16


@dataclasses.dataclass
class ModuleTrack:
    """What the bridge knows of one module."""
    node_id: int
    joint: str | None                 # joint name, None for the head module
    feedback: proto.Feedback | None = None
    feedback_s: float = -math.inf     # s, when the last FEEDBACK was read
    # The last few FEEDBACK records by the SYNC they answer (oldest first), so that a
    # joint state can be one SYNC's set when modules answer at different times.
    recent_feedback: collections.OrderedDict = dataclasses.field(
        default_factory=collections.OrderedDict)
    status: proto.Status | None = None
    status_s: float = -math.inf
    lag_cycles: int = 0               # SYNCs between the one answered and the last sent
    feedback_frames: int = 0
    late_replies: int = 0
    stale: bool = True
    # STATE of the last FEEDBACK or STATUS read, in arrival order: frames read in one
    # cycle share a time stamp, and a STATUS sent on a state change may follow the
    # FEEDBACK that still showed the old state.
    reported_state: proto.ModuleState | None = None
    # A FEEDBACK STATE (UNCONFIRMED_FEEDBACK_STATES) its STATUS has not confirmed yet.
    unconfirmed_state: proto.ModuleState | None = None
    unconfirmed_reports: int = 0

    @property
    def label(self) -> str:
        return f'module {self.node_id} ({self.joint or "head"})'

    @property
    def faulted(self) -> bool:
        return self.fault_code is not proto.FaultCode.NONE \
            or self.reported_state is proto.ModuleState.FAULT

    @property
    def fault_text(self) -> str:
        """What the fault is, e.g. ``fault OVERCURRENT (motor over-current)``."""
        code = self.fault_code
        if code is proto.FaultCode.NONE:
            return 'fault: STATUS reports state FAULT without a fault code'
        return f'fault {code.name} ({FAULT_TEXT.get(code, "unknown")})'

    @property
    def fault_code(self) -> proto.FaultCode:
        return self.status.fault_code if self.status else proto.FaultCode.NONE

    @property
    def last_heard_s(self) -> float:
        """s, when the frame its staleness is judged on last came (STATUS for the head)."""
        return self.status_s if self.joint is None else self.feedback_s


@dataclasses.dataclass(frozen=True)
class JointStateSample:
    stamp_s: float            # s, when the SYNC the newest feedback answers was sent: the
                              # instant its positions were sampled and the end of the interval
                              # its velocities and efforts are means over (the DBC's FEEDBACK)
    positions: np.ndarray     # rad, NaN for a joint never heard from
    velocities: np.ndarray    # rad/s
    efforts: np.ndarray       # N*m
    sync_echo: int = -1       # the SYNC counter all its joints answer; -1: latest of each
