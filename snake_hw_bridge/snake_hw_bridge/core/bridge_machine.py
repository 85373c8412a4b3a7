"""The bridge's state machine (ROS-free, bus-free): ``handle(event, now_s) -> Reaction``.

Everything the bridge decides is here: what a decoded frame means, the watchdogs,
the transitions, which frames to send and what a frame that went out (or did not)
changes. It never touches a bus and starts no thread: it answers each event with the
frames to send and is told, by a :class:`FrameSent` event, whether each went out.
One thread calls it (the node's executor); the bus's counters in ``health`` are also
updated by the shell's heartbeat sender. :mod:`.bridge` (``BridgeCore``) is the shell
that moves frames between this machine and a python-can bus, and runs the trajectory
intake thread.

States::

    DISABLED --enable / trajectory (auto_enable)--> ENABLED
    ENABLED  --no trajectory for command_timeout_s--> HOLDING (last setpoint, zero velocity)
    HOLDING  --trajectory--> ENABLED;  --no trajectory for disable_timeout_s--> DISABLED
    any      --emergency_stop / ESTOP frame seen--> ESTOP   (latched until enable(True))
    ENABLED/HOLDING --stale or faulted module, bus-off--> FAULT (modules disabled; latched)

A control cycle is: trajectories prepared since the last one, the frames read, then
:class:`Watch` (the watchdogs; what they send goes out, or is owed, before the rest
of the cycle is decided), then :class:`Tick`: the frames still owed (retries), the
ESTOP repeat while latched, then the setpoints one by one and, once all of them went
out, the SYNC that makes the modules apply them at once: without all setpoints the
SYNC is skipped, so the modules keep the previous complete set instead of a mix.
"""
from __future__ import annotations

import collections
import dataclasses
import enum
import math

import can
import numpy as np

from . import protocol as proto
from .bridge_state import (
    LATE_FEEDBACK_CYCLES,
    MOVING,
    RECENT_FEEDBACK,
    BridgeSettings,
    BridgeState,
    JointStateSample,
    ModuleTrack,
)
from .bus_load import worst_case_frame_bits
from .canbus import BusHealth
from .diagnostics import Level
from .loop_rate import LoopRate
from .trajectory import SetpointLimiter, TooManyPoints, Trajectory, TrajectoryRejected, step_dt

# FEEDBACK STATEs that stop the robot only once the module's STATUS says so (STATUS is
# authoritative, as a CANopen EMCY is): the module sends STATUS at once on a state
# change, so a real one is confirmed within a cycle; a corrupted FEEDBACK is not.
UNCONFIRMED_FEEDBACK_STATES = (proto.ModuleState.FAULT, proto.ModuleState.DISABLED,
                               proto.ModuleState.WATCHDOG_STOP)
# A trajectory whose header stamp is this far from its arrival (s, either way) is
# followed as stamped (a future one waits, a past one is mostly over), but warned about
# at most once per STAMP_WARN_PERIOD_S and counted: it is a clock mismatch, not a plan.
STAMP_SKEW_WARN_S = 1.0
STAMP_WARN_PERIOD_S = 1.0
HOST_STATE = {BridgeState.DISABLED: proto.HostState.DISABLED,
              BridgeState.ENABLED: proto.HostState.ENABLED,
              BridgeState.HOLDING: proto.HostState.ENABLED,
              BridgeState.ESTOP: proto.HostState.ESTOP,
              BridgeState.FAULT: proto.HostState.FAULT}


# -- events (what happened) ---------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Watch:
    """A control cycle begins: its count, the loop rate, the watchdogs."""


@dataclasses.dataclass(frozen=True)
class Tick:
    """The control cycle's sending, after :class:`Watch`: frames owed, setpoints, SYNC."""


@dataclasses.dataclass(frozen=True)
class FrameReceived:
    """A frame read from the bus (data or SocketCAN error frame). Reply: True if it was
    a valid FEEDBACK."""
    frame: can.Message


@dataclasses.dataclass(frozen=True)
class TrajectoryReady:
    """A validated trajectory that arrived at ``received_s`` (s), the time it is taken at
    (the event's ``now_s`` is when the cycle got to it). Reply: the trajectory."""
    trajectory: Trajectory
    received_s: float


@dataclasses.dataclass(frozen=True)
class TrajectoryRefused:
    """A trajectory that failed validation (the reason is the exception's text)."""
    error: TrajectoryRejected


@dataclasses.dataclass(frozen=True)
class EnableRequest:
    """The ~/enable service. Reply: (success, message)."""
    on: bool


@dataclasses.dataclass(frozen=True)
class EstopRequest:
    """The ~/emergency_stop service (or another cause). Reply: the message."""
    reason: str = 'e-stop service'
    source: proto.EstopSource = proto.EstopSource.OPERATOR


class Delivery(enum.Enum):
    """What a frame's fate changes (see :meth:`BridgeMachine.handle` for FrameSent)."""
    COMMAND = 'command'      # must go out: if refused, owed (retried every cycle until sent);
                             # it replaces an owed frame of its id (a newer command)
    ONCE = 'once'            # a refusal owes nothing (a retry, an ESTOP repeat); a retry
                             # that goes out pays what was owed
    SETPOINT = 'setpoint'    # one of the cycle's setpoints: the next one only after it went out
    SYNC = 'sync'


@dataclasses.dataclass(frozen=True)
class Transmission:
    """A frame the machine wants on the bus."""
    frame: can.Message
    delivery: Delivery


@dataclasses.dataclass(frozen=True)
class HeartbeatChange:
    """The periodic heartbeat's new content (the host state changed)."""
    frame: can.Message


@dataclasses.dataclass(frozen=True)
class FrameSent:
    """Whether a :class:`Transmission` went out (the bus refused it if not); its
    ``now_s`` is when (a SYNC's joint state is stamped with it)."""
    transmission: Transmission
    sent: bool


@dataclasses.dataclass
class Reaction:
    """The machine's answer to one event: outputs in order, and the event's reply."""
    outputs: list[Transmission | HeartbeatChange] = dataclasses.field(default_factory=list)
    reply: object = None


@dataclasses.dataclass
class _CycleSetpoints:
    """The setpoints of the cycle under way: sent one by one, the last setpoints once all
    went out (whether the SYNC after them does or not)."""
    positions: np.ndarray
    velocities: np.ndarray
    frames: collections.deque
    sampled_s: float          # s, the cycle's time the trajectory was sampled at


class BridgeMachine:
    """Trajectories -> SETPOINT + SYNC frames; FEEDBACK/STATUS -> joint states, diagnostics.

    description: the robot (joint names, limits, node ids). Times are the caller's
    clock in s (the node's clock; monotonic in tests).
    """

    def __init__(self, description, settings: BridgeSettings | None = None):
        self.settings = settings or BridgeSettings()
        self.protocol = proto.Protocol.for_description(description)
        self.joint_names = tuple(description.joint_names)
        self.limiter = SetpointLimiter(description.limits.position, description.limits.velocity)
        self.feedback_bounds = proto.FeedbackBounds.for_limits(description.limits.position,
                                                               description.limits.velocity)
        self.health = BusHealth()
        self.modules = [ModuleTrack(node, self.joint_names[k] if k < len(self.joint_names)
                                    else None)
                        for k, node in enumerate(self.protocol.node_ids)]
        self._by_node = {m.node_id: m for m in self.modules}
        self._servos = self.modules[:len(self.joint_names)]
        self.events: collections.deque[tuple[Level, str]] = collections.deque(maxlen=256)
        self.state = BridgeState.DISABLED
        self.reason = 'startup'
        self._auto_enable_allowed = True
        self._trajectory: Trajectory | None = None
        self.last_command_s = -math.inf               # s, when the last trajectory was accepted
        self._enabled_s = -math.inf
        self._setpoint_q: np.ndarray | None = None     # rad, the last setpoints sent
        self._setpoint_s = -math.inf                   # s, when they were sent
        self._cycle: _CycleSetpoints | None = None
        self._sync_counter = 0                         # of the SYNC last handed out
        self.loop_rate = LoopRate()
        self.last_setpoints: tuple[np.ndarray, np.ndarray] | None = None
        self._syncs_sent = 0
        self._last_sync = -1                          # counter of the last SYNC sent
        self._sync_sent_s = [-math.inf] * 256         # s, when each SYNC counter was last sent
        self._estop_sent_s = -math.inf
        self._owed: dict[int, can.Message] = {}       # id -> command frame that must still go
        self.counts = collections.Counter()
        self.last_rejection = ''
        self._new_rejections: collections.deque[str] = collections.deque(maxlen=16)
        self.last_rx_error = ''
        self.last_stamp_skew_s = 0.0                  # s, stamp - arrival of the last skewed one
        self._stamp_warned_s = -math.inf
        self.bits_seen = 0                            # worst-case bits of the frames sent and read
        self._reaction = Reaction()
        self._handlers = {Watch: self._on_watch, Tick: self._on_tick, FrameReceived: self._on_frame,
                          TrajectoryReady: self._on_trajectory,
                          TrajectoryRefused: self._on_refused, EnableRequest: self._on_enable,
                          EstopRequest: self._on_estop, FrameSent: self._on_sent}

    @property
    def last_sync(self) -> int:
        """SYNC_COUNTER of the last SYNC sent, -1 before the first."""
        return self._last_sync

    def handle(self, event, now_s: float) -> Reaction:
        """React to ``event`` at ``now_s`` (s): the frames to send, in order, and the reply.

        Report each Transmission's fate back as :class:`FrameSent` before the next event:
        what it changes (the next setpoint, the SYNC counter, a frame owed) follows from it.
        """
        self._reaction = Reaction()
        self._reaction.reply = self._handlers[type(event)](event, now_s)
        return self._reaction

    def heartbeat_frame(self) -> can.Message:
        """The heartbeat for the current state."""
        return self.protocol.heartbeat_frame(HOST_STATE[self.state])

    def shutdown_frames(self) -> list[can.Message]:
        """What to send before the bus is released: disable the modules if they move."""
        return [self.protocol.enable_frame(False)] if self.state in MOVING else []

    def take_rejections(self) -> list[str]:
        """Reasons of the trajectories rejected since the last call (for the node's log)."""
        reasons = list(self._new_rejections)
        self._new_rejections.clear()
        return reasons

    def _send(self, frame: can.Message, delivery: Delivery = Delivery.COMMAND) -> None:
        if delivery is Delivery.COMMAND:
            # A newer command replaces one still owed: a refused ENABLE(True) must not
            # follow the ENABLE(False) of a fault.
            self._owed.pop(frame.arbitration_id, None)
        self._reaction.outputs.append(Transmission(frame, delivery))

    # -- trajectories and requests ----------------------------------------------------------
    def _on_refused(self, event: TrajectoryRefused, now_s: float) -> None:
        # No event: the node logs the reason, throttled (a bad publisher repeats).
        self.counts['trajectories_rejected'] += 1
        if isinstance(event.error, TooManyPoints):
            self.counts['trajectories_too_long'] += 1
        self.last_rejection = str(event.error)
        self._new_rejections.append(str(event.error))

    def _on_trajectory(self, event: TrajectoryReady, now_s: float) -> Trajectory:
        trajectory, now_s = event.trajectory, event.received_s
        self.counts['trajectories_accepted'] += 1
        skew = trajectory.start_s - now_s
        if abs(skew) > STAMP_SKEW_WARN_S:
            self.counts['stamps_skewed'] += 1
            self.last_stamp_skew_s = skew
            if now_s - self._stamp_warned_s >= STAMP_WARN_PERIOD_S:
                self._stamp_warned_s = now_s
                self._event(Level.WARN, f'trajectory header stamp {skew:+.3g} s from its '
                                        f'arrival (more than {STAMP_SKEW_WARN_S:g} s): clocks '
                                        f'differ? ({self.counts["stamps_skewed"]} so far)')
        self._trajectory = trajectory
        self.last_command_s = now_s
        if self.state is BridgeState.HOLDING:
            self._set_state(BridgeState.ENABLED, 'following trajectory')
        elif (self.state is BridgeState.DISABLED and self.settings.auto_enable
              and self._auto_enable_allowed):
            blockers = self._enable_blockers()
            if blockers:
                self.counts['auto_enable_refused'] += 1
                self.reason = 'cannot enable: ' + '; '.join(blockers)
            else:
                self._enable(now_s, 'enabled by the first trajectory')
        return trajectory

    def _on_enable(self, event: EnableRequest, now_s: float) -> tuple[bool, str]:
        if not event.on:
            if self.state is BridgeState.ESTOP:
                return True, 'e-stop stays latched until enable(true)'
            self._disable('disabled by operator', allow_auto_enable=False)
            return True, 'disabled'
        if self.state in MOVING:
            return True, 'already enabled'
        blockers = self._enable_blockers()
        if blockers:
            return False, 'cannot enable: ' + '; '.join(blockers)
        # Whatever was commanded before a stop is stale: hold until a new trajectory.
        self._trajectory = None
        self.last_command_s = now_s
        self._enable(now_s, 'enabled by operator')
        return True, 'enabled'

    def _on_estop(self, event: EstopRequest, now_s: float) -> str:
        """Send ESTOP at once (repeated while latched) and latch until enable(True)."""
        self._owed.pop(proto.ENABLE_ID, None)       # an ENABLE still owed must not follow
        self._send(self.protocol.estop_frame(event.source))
        self._trajectory = None
        self._auto_enable_allowed = False
        self._set_state(BridgeState.ESTOP, event.reason, Level.ERROR)
        return f'emergency stop sent: {event.reason}'

    # -- the control cycle ------------------------------------------------------------------
    def _on_watch(self, event: Watch, now_s: float) -> None:
        self.counts['cycles'] += 1
        self.loop_rate.tick(now_s)
        self._watch(now_s)

    def _on_tick(self, event: Tick, now_s: float) -> None:
        for frame_id in sorted(self._owed):
            self._send(self._owed[frame_id], Delivery.ONCE)
        if self.state is BridgeState.ESTOP and \
                now_s - self._estop_sent_s >= proto.ESTOP_REPEAT_PERIOD_S:
            self._send(self.protocol.estop_frame(), Delivery.ONCE)
        if self.state in MOVING:
            self._start_setpoints(now_s)
        else:
            self._send_sync()

    def _start_setpoints(self, now_s: float) -> None:
        if self.state is BridgeState.ENABLED and self._trajectory is not None:
            q, dq = self._trajectory.sample(now_s)
        else:
            q, dq = self._setpoint_q, np.zeros(len(self.joint_names))
        # The step bound covers the time since the last setpoint (bounded, see step_dt):
        # with the nominal period a slow loop would shrink the gait.
        dt = step_dt(now_s - self._setpoint_s, self.settings.period_s)
        q, dq, clamped = self.limiter.apply(q, dq, self._setpoint_q, dt)
        self.counts['setpoint_clamps'] += clamped
        self._cycle = _CycleSetpoints(q, dq, collections.deque(self.protocol.setpoint_frames(q, dq)),
                                      now_s)
        self._on_setpoint_sent(True, now_s)

    def _send_sync(self) -> None:
        self._sync_counter = (self._last_sync + 1) % 256
        self._send(self.protocol.sync_frame(self._sync_counter), Delivery.SYNC)

    def _on_sent(self, event: FrameSent, now_s: float) -> None:
        frame, delivery = event.transmission.frame, event.transmission.delivery
        if event.sent:
            self.counts['tx_frames'] += 1
            self.bits_seen += worst_case_frame_bits(len(frame.data))
            if frame.arbitration_id == proto.ESTOP_ID:
                self._estop_sent_s = now_s
        if delivery is Delivery.COMMAND and not event.sent:
            self._owed[frame.arbitration_id] = frame
        elif delivery is Delivery.ONCE and event.sent and self._owed.get(frame.arbitration_id) is frame:
            del self._owed[frame.arbitration_id]
        elif delivery is Delivery.SETPOINT:
            self._on_setpoint_sent(event.sent, now_s)
        elif delivery is Delivery.SYNC and event.sent:
            self._last_sync = self._sync_counter
            self._sync_sent_s[self._last_sync] = now_s
            self._syncs_sent += 1

    def _on_setpoint_sent(self, sent: bool, now_s: float) -> None:
        """The cycle's next setpoint, or its SYNC once all went out."""
        cycle, self._cycle = self._cycle, None
        if cycle is None:
            return                   # not this machine's cycle (a caller's mistake)
        if not sent:
            self.counts['cycles_without_sync'] += 1
        elif cycle.frames:
            self._cycle = cycle
            self._send(cycle.frames.popleft(), Delivery.SETPOINT)
        else:
            self._setpoint_q, self._setpoint_s = cycle.positions, cycle.sampled_s
            self.last_setpoints = (cycle.positions, cycle.velocities)
            self._send_sync()

    # -- receiving --------------------------------------------------------------------------
    def _on_frame(self, event: FrameReceived, now_s: float) -> bool:
        msg = event.frame
        self.counts['rx_frames'] += 1
        self.bits_seen += worst_case_frame_bits(min(len(msg.data), 8))
        if msg.is_error_frame:
            self._on_bus_change(self.health.on_error_frame(msg))
            return False
        try:
            record = self.protocol.decode(msg)
            if isinstance(record, proto.Feedback):
                # A reply older than the feedback timeout would leave it stale anyway.
                self.feedback_bounds.check(record, self._last_sync, self._syncs_sent,
                                           max(self.settings.feedback_timeout_cycles,
                                               LATE_FEEDBACK_CYCLES + 1))
        except proto.FrameError as exc:
            self.counts[f'rx_{exc.kind.value}'] += 1
            self.last_rx_error = str(exc)
            return False
        self.counts['rx_valid'] += 1
        self._on_bus_change(self.health.on_data_frame())
        return self._on_record(record, now_s)

    def _on_record(self, record, now_s: float) -> bool:
        if isinstance(record, proto.Feedback):
            module = self._by_node[record.node_id]
            module.feedback, module.feedback_s = record, now_s
            module.recent_feedback.pop(record.sync_echo, None)
            module.recent_feedback[record.sync_echo] = record
            while len(module.recent_feedback) > RECENT_FEEDBACK:
                module.recent_feedback.popitem(last=False)
            self._feedback_state(module, record.state)
            module.feedback_frames += 1
            module.lag_cycles = (self._last_sync - record.sync_echo) % 256
            if module.lag_cycles > LATE_FEEDBACK_CYCLES:
                module.late_replies += 1
            return True
        if isinstance(record, proto.Status):
            module = self._by_node[record.node_id]
            module.status, module.status_s = record, now_s
            module.reported_state = record.state
            module.unconfirmed_state = None
            if module.faulted:
                # At once, not at the watchdog pass: a newer STATUS read in the same
                # cycle would hide this report.
                self._fault(f'{module.label} {module.fault_text}')
        elif isinstance(record, proto.Estop):
            if self.state is not BridgeState.ESTOP:
                self._on_estop(EstopRequest('ESTOP frame from another node on the bus'), now_s)
        elif isinstance(record, proto.Heartbeat):
            self.counts['rx_heartbeats'] += 1   # ours, looped back by SocketCAN's BCM
        else:
            self.counts['rx_other_host_frames'] += 1
        return False

    def _feedback_state(self, module: ModuleTrack, state: proto.ModuleState) -> None:
        """FEEDBACK's STATE: a stop state the module's last STATUS does not show waits for
        the STATUS that confirms it (see UNCONFIRMED_FEEDBACK_STATES)."""
        confirmed = module.status.state if module.status else None
        if state in UNCONFIRMED_FEEDBACK_STATES and state is not confirmed:
            if module.unconfirmed_state is not state:
                module.unconfirmed_reports += 1
                self.counts['unconfirmed_state_reports'] += 1
                self._event(Level.WARN, f'{module.label}: FEEDBACK says {state.name}, '
                                        f'waiting for its STATUS to confirm')
            module.unconfirmed_state = state
            return
        module.unconfirmed_state = None
        module.reported_state = state

    def _on_bus_change(self, change: str | None) -> None:
        if change == 'bus-off':
            self._event(Level.ERROR, 'CAN bus-off: the controller stopped transmitting')
            self._fault('CAN bus-off')
        elif change == 'recovered':
            self._event(Level.WARN, f'CAN bus recovered from bus-off '
                                    f'({self.health.recoveries} time(s))')

    # -- watchdogs --------------------------------------------------------------------------
    def _watch(self, now_s: float) -> None:
        if self.state in MOVING:
            age = now_s - self.last_command_s
            if age > self.settings.disable_timeout_s:
                self._disable(f'command timeout: no trajectory for {age:.2f} s',
                              allow_auto_enable=True)
            elif self.state is BridgeState.ENABLED and age > self.settings.command_timeout_s:
                self._set_state(BridgeState.HOLDING,
                                f'no trajectory for {age:.2f} s: holding pose', Level.WARN)
        for module in self.modules:
            stale = self._is_stale(module, now_s)
            if stale != module.stale:
                module.stale = stale
                if stale:
                    self._event(Level.ERROR, f'{module.label} stale: no frames for '
                                             f'{now_s - module.last_heard_s:.3f} s')
                else:
                    self._event(Level.OK, f'{module.label} reporting')
        if self.state not in MOVING:
            return
        problems = [f'{m.label} stale' for m in self.modules if m.stale]
        problems += [f'{m.label} {m.fault_text}' for m in self.modules if m.faulted]
        grace_s = self.settings.feedback_timeout_cycles * self.settings.period_s
        if now_s - self._enabled_s > grace_s:
            if any(m.reported_state is proto.ModuleState.ESTOP for m in self.modules):
                self._on_estop(EstopRequest('a module reports ESTOP'), now_s)
                return
            problems += [f'{m.label} not enabled ({m.reported_state.name})'
                         for m in self._servos if not m.stale
                         and m.reported_state is not proto.ModuleState.ENABLED]
        if problems:
            self._fault('; '.join(problems))

    def _is_stale(self, module: ModuleTrack, now_s: float) -> bool:
        if module.joint is None:
            return now_s - module.status_s > self.settings.status_timeout_s
        return now_s - module.feedback_s > \
            self.settings.feedback_timeout_cycles * self.settings.period_s

    def _enable_blockers(self) -> list[str]:
        blockers = [f'{m.label} {"silent" if m.stale else m.fault_text}'
                    for m in self.modules if m.stale or m.fault_code is not proto.FaultCode.NONE]
        if self.health.state == 'bus-off':
            blockers.append('CAN bus-off')
        return blockers

    # -- transitions ------------------------------------------------------------------------
    def _enable(self, now_s: float, reason: str) -> None:
        self._owed.pop(proto.ESTOP_ID, None)
        self._send(self.protocol.enable_frame(True))
        # Start from where the joints are: enabling never jumps.
        self._setpoint_q = np.array([m.feedback.position for m in self._servos])
        self._setpoint_s = now_s
        self._enabled_s = now_s
        self._set_state(BridgeState.ENABLED, reason)

    def _disable(self, reason: str, allow_auto_enable: bool) -> None:
        self._send(self.protocol.enable_frame(False))
        self._trajectory = None
        self._auto_enable_allowed = allow_auto_enable
        self._set_state(BridgeState.DISABLED, reason, Level.WARN)

    def _fault(self, reason: str) -> None:
        """Safe stop: disable every module and latch until enable(True)."""
        if self.state not in MOVING:
            return
        self._send(self.protocol.enable_frame(False))
        self._trajectory = None
        self._auto_enable_allowed = False
        self._set_state(BridgeState.FAULT, reason, Level.ERROR)

    def _set_state(self, state: BridgeState, reason: str, level: Level = Level.OK) -> None:
        changed = state is not self.state
        self.state, self.reason = state, reason
        if changed:
            self._event(level, f'{state.value}: {reason}')
            self._reaction.outputs.append(HeartbeatChange(self.heartbeat_frame()))

    def _event(self, level: Level, text: str) -> None:
        self.events.append((level, text))

    # -- outputs ----------------------------------------------------------------------------
    def joint_state(self) -> JointStateSample:
        """The newest joint state (:meth:`joint_states_since`), whatever was taken before."""
        return self.joint_states_since(-math.inf)[-1]

    def joint_states_since(self, stamp_s: float) -> list[JointStateSample]:
        """The joint states newer than ``stamp_s`` (s), oldest first: one per SYNC that
        every fresh module has answered, stamped with that SYNC (a set sampled at one
        instant). Every such SYNC, not just the newest: the FEEDBACK's torque is a mean
        over the interval since the previous SYNC, and a consumer that misses an
        interval gets its work wrong. While the last SYNC's answers are still coming in,
        nothing newer (a set half of one SYNC and half of the one before is no sample).
        Only when no SYNC has been answered by all for more than LATE_FEEDBACK_CYCLES
        (a module silent but not yet stale), the latest feedback of each joint. NaN for
        a joint never heard from; a stale joint's values stay as last read.
        """
        fresh = [m for m in self._servos if not m.stale and m.recent_feedback]
        common = set.intersection(*(set(m.recent_feedback) for m in fresh)) if fresh else set()

        def age(echo):                        # SYNCs sent since it
            return (self._last_sync - echo) % 256
        newest = min((age(e) for m in fresh for e in m.recent_feedback), default=0)
        if common and min(map(age, common)) - newest <= LATE_FEEDBACK_CYCLES:
            echoes = sorted((e for e in common if self._sync_sent_s[e] > stamp_s), key=age,
                            reverse=True)                              # oldest first
            if echoes or stamp_s > -math.inf:
                return [self._sync_set(echo) for echo in echoes]
        latest = self._sync_set(None)
        return [latest] if latest.stamp_s > stamp_s or stamp_s == -math.inf else []

    def _sync_set(self, echo: int | None) -> JointStateSample:
        """Each joint's FEEDBACK answering SYNC ``echo`` (its latest if it has none, or
        if ``echo`` is None), stamped with that SYNC's send time."""
        n = len(self._servos)
        q, dq, tau = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
        stamp = -math.inf
        for k, module in enumerate(self._servos):
            record = module.recent_feedback.get(echo, module.feedback)
            if record is not None:
                q[k], dq[k], tau[k] = record.position, record.velocity, record.torque
                sampled_s = self._sync_sent_s[record.sync_echo]
                stamp = max(stamp, sampled_s if sampled_s > -math.inf else module.feedback_s)
        return JointStateSample(stamp, q, dq, tau, -1 if echo is None else echo)
