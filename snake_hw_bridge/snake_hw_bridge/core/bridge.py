"""The bridge between joint trajectories and the modules' CAN frames (ROS-free).

One :meth:`BridgeCore.step` per control cycle: read what the modules sent
(queued by the Notifier thread), run the watchdogs, send the setpoints and the
SYNC that makes all modules apply them at once. Services and trajectories
arrive between steps on the same thread. The node only translates messages.

States::

    DISABLED --enable / trajectory (auto_enable)--> ENABLED
    ENABLED  --no trajectory for command_timeout_s--> HOLDING (last setpoint, zero velocity)
    HOLDING  --trajectory--> ENABLED;  --no trajectory for disable_timeout_s--> DISABLED
    any      --emergency_stop / ESTOP frame seen--> ESTOP   (latched until enable(True))
    ENABLED/HOLDING --stale or faulted module, bus-off--> FAULT (modules disabled; latched)
"""
from __future__ import annotations

import collections
import dataclasses
import math
from typing import Callable

import can
import numpy as np

from . import protocol as proto
from .bridge_diagnostics import BridgeDiagnostics
from .bridge_state import (  # noqa: F401  (BridgeSettings, JointStateSample: this module's API too)
    LATE_FEEDBACK_CYCLES,
    MOVING,
    RECENT_FEEDBACK,
    BridgeSettings,
    BridgeState,
    JointStateSample,
    ModuleTrack,
)
from .bus_load import worst_case_frame_bits
from .canbus import (
    BoundedRxQueue,
    BusConfig,
    BusHealth,
    ClosedOnExit,
    open_bus,
    send_without_blocking,
    start_periodic,
)
from .diagnostics import DiagnosticItem, Level
from .loop_rate import LoopRate
from .trajectory import (
    SetpointLimiter,
    TooManyPoints,
    Trajectory,
    TrajectoryRejected,
    check_point_count,
    make_trajectory,
    step_dt,
)
from .trajectory_intake import TrajectoryIntake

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


@dataclasses.dataclass(frozen=True)
class TrajectoryJob:
    """A received trajectory message, to be prepared off the control loop.

    fields: () -> (joint names, times s, positions rows, velocities rows, stamp s or
    None), the message conversion (conversions.trajectory_fields_from_cdr);
    received_s: s, node clock, when it arrived (its start if the stamp is zero).
    """
    fields: Callable[[], tuple]
    received_s: float


class BridgeCore(ClosedOnExit):
    """Trajectories -> SETPOINT + SYNC frames; FEEDBACK/STATUS -> joint states, diagnostics.

    bus: any python-can bus; the core owns it from here on (``close`` shuts it down).
    description: the robot (joint names, limits, node ids).
    """

    def __init__(self, bus: can.BusABC, description, settings: BridgeSettings | None = None,
                 config: BusConfig | None = None):
        self.bus = bus
        self.config = config
        self.settings = settings or BridgeSettings()
        self.protocol = proto.Protocol.for_description(description)
        self.joint_names = tuple(description.joint_names)
        self.limiter = SetpointLimiter(description.limits.position, description.limits.velocity)
        self.feedback_bounds = proto.FeedbackBounds.for_limits(description.limits.position,
                                                               description.limits.velocity)
        self._syncs_sent = 0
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
        self.loop_rate = LoopRate()
        self.last_setpoints: tuple[np.ndarray, np.ndarray] | None = None
        self._last_sync = -1                          # counter of the last SYNC sent
        self._sync_sent_s = [-math.inf] * 256         # s, when each SYNC counter was last sent
        self._estop_sent_s = -math.inf
        self._retry: dict[int, can.Message] = {}      # id -> frame that must still go out
        self.counts = collections.Counter()
        self.last_rejection = ''
        self._new_rejections: collections.deque[str] = collections.deque(maxlen=16)
        self.last_rx_error = ''
        self.last_stamp_skew_s = 0.0                  # s, stamp - arrival of the last skewed one
        self._stamp_warned_s = -math.inf
        self.bits_seen = 0                            # worst-case bits of the frames sent and read
        self._diagnostics = BridgeDiagnostics()
        self._closed = False
        self.rx = BoundedRxQueue(self.settings.rx_queue_size)
        self._heartbeat = start_periodic(
            bus, self.protocol.heartbeat_frame(proto.HostState.DISABLED),
            proto.HEARTBEAT_PERIOD_S, self.health)
        self.notifier = can.Notifier(bus, [self.rx], timeout=0.05)
        self.intake = TrajectoryIntake(self._prepare)

    @classmethod
    def open(cls, config: BusConfig, description, settings: BridgeSettings | None = None):
        """Open the bus of ``config`` and build the core on it."""
        return cls(open_bus(config), description, settings, config)

    @property
    def last_sync(self) -> int:
        """SYNC_COUNTER of the last SYNC sent, -1 before the first."""
        return self._last_sync

    # -- commands ---------------------------------------------------------------------------
    def set_trajectory(self, joint_names, times_s, positions, velocities, start_s: float,
                       now_s: float, max_points: int | None = None) -> Trajectory:
        """Accept a trajectory at once (see trajectory.make_trajectory); raises
        TrajectoryRejected. A rejected trajectory changes nothing and feeds no watchdog.

        The in-process API (tests, benchmarks: arrays, no message to convert), so no
        point bound unless ``max_points``; the node uses :meth:`receive_trajectory`,
        which bounds messages to MAX_TRAJECTORY_POINTS and prepares them off the loop.
        """
        try:
            trajectory = make_trajectory(joint_names, times_s, positions, velocities, start_s,
                                         self.joint_names, max_points)
        except TrajectoryRejected as exc:
            self._rejected(exc)
            raise
        return self._accept(trajectory, now_s)

    def receive_trajectory(self, point_count: int, fields: Callable[[], tuple],
                           received_s: float) -> str | None:
        """A trajectory message arrived (the subscription callback): checked for its size
        at once, converted and validated on the intake thread, applied by the next
        :meth:`step`. Returns the reason if it is rejected at once, else None.

        point_count: its points, read without converting it (conversions.
        trajectory_point_count); fields: the conversion, see :class:`TrajectoryJob`.
        """
        try:
            check_point_count(point_count)
        except TooManyPoints as exc:
            self._rejected(exc)
            return str(exc)
        self.intake.submit(TrajectoryJob(fields, received_s))
        return None

    def _prepare(self, job: TrajectoryJob) -> Trajectory:
        """On the intake thread: the message's conversion and validation."""
        names, times, positions, velocities, stamp = job.fields()
        return make_trajectory(names, times, positions, velocities,
                               job.received_s if stamp is None else stamp, self.joint_names)

    def take_rejections(self) -> list[str]:
        """Reasons of the trajectories rejected since the last call (for the node's log)."""
        reasons = list(self._new_rejections)
        self._new_rejections.clear()
        return reasons

    def _rejected(self, exc: TrajectoryRejected) -> None:
        # No event: the node logs the reason, throttled (a bad publisher repeats).
        self.counts['trajectories_rejected'] += 1
        if isinstance(exc, TooManyPoints):
            self.counts['trajectories_too_long'] += 1
        self.last_rejection = str(exc)
        self._new_rejections.append(str(exc))

    def _accept(self, trajectory: Trajectory, now_s: float) -> Trajectory:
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
            blockers = self._enable_blockers(now_s)
            if blockers:
                self.counts['auto_enable_refused'] += 1
                self.reason = 'cannot enable: ' + '; '.join(blockers)
            else:
                self._enable(now_s, 'enabled by the first trajectory')
        return trajectory

    def enable(self, on: bool, now_s: float) -> tuple[bool, str]:
        """The ~/enable service: (success, message)."""
        if not on:
            if self.state is BridgeState.ESTOP:
                return True, 'e-stop stays latched until enable(true)'
            self._disable(now_s, 'disabled by operator', allow_auto_enable=False)
            return True, 'disabled'
        if self.state in MOVING:
            return True, 'already enabled'
        blockers = self._enable_blockers(now_s)
        if blockers:
            return False, 'cannot enable: ' + '; '.join(blockers)
        # Whatever was commanded before a stop is stale: hold until a new trajectory.
        self._trajectory = None
        self.last_command_s = now_s
        self._enable(now_s, 'enabled by operator')
        return True, 'enabled'

    def emergency_stop(self, now_s: float, reason: str = 'e-stop service',
                       source: proto.EstopSource = proto.EstopSource.OPERATOR) -> str:
        """Send ESTOP at once (repeated while latched) and latch until enable(True)."""
        self._retry.pop(proto.ENABLE_ID, None)      # an ENABLE still to go must not follow
        if self._send(self.protocol.estop_frame(source)):
            self._estop_sent_s = now_s
        self._trajectory = None
        self._auto_enable_allowed = False
        self._set_state(BridgeState.ESTOP, reason, Level.ERROR)
        return f'emergency stop sent: {reason}'

    # -- the control cycle ----------------------------------------------------------------
    def step(self, now_s: float) -> bool:
        """One control cycle at ``now_s`` (s); True if new feedback arrived."""
        self.counts['cycles'] += 1
        self.loop_rate.tick(now_s)
        for job, result in self.intake.take():
            if isinstance(result, TrajectoryRejected):
                self._rejected(result)
            else:
                self._accept(result, job.received_s)
        new_feedback = self._drain(now_s)
        self._watch(now_s)
        for frame_id in sorted(self._retry):
            if self._send(self._retry[frame_id], retry=False):
                del self._retry[frame_id]
        if self.state is BridgeState.ESTOP and \
                now_s - self._estop_sent_s >= proto.ESTOP_REPEAT_PERIOD_S:
            if self._send(self.protocol.estop_frame(), retry=False):
                self._estop_sent_s = now_s
        # Without all setpoints the SYNC is skipped: the modules then keep applying
        # the previous complete set instead of a mix of old and new.
        if self.state not in MOVING or self._send_setpoints(now_s):
            self._send_sync(now_s)
        return new_feedback

    def _send_setpoints(self, now_s: float) -> bool:
        if self.state is BridgeState.ENABLED and self._trajectory is not None:
            q, dq = self._trajectory.sample(now_s)
        else:
            q, dq = self._setpoint_q, np.zeros(len(self.joint_names))
        # The step bound covers the time since the last setpoint (bounded, see step_dt):
        # with the nominal period a slow loop would shrink the gait.
        dt = step_dt(now_s - self._setpoint_s, self.settings.period_s)
        q, dq, clamped = self.limiter.apply(q, dq, self._setpoint_q, dt)
        self.counts['setpoint_clamps'] += clamped
        if not all(self._send(f, retry=False) for f in self.protocol.setpoint_frames(q, dq)):
            self.counts['cycles_without_sync'] += 1
            return False
        self._setpoint_q = q
        self._setpoint_s = now_s
        self.last_setpoints = (q, dq)
        return True

    def _send_sync(self, now_s: float) -> None:
        counter = (self._last_sync + 1) % 256
        if self._send(self.protocol.sync_frame(counter), retry=False):
            self._last_sync = counter
            self._sync_sent_s[counter] = now_s
            self._syncs_sent += 1

    def _send(self, frame: can.Message, retry: bool = True) -> bool:
        """Send without blocking; a failed command frame (``retry``) goes out next cycle."""
        if send_without_blocking(self.bus, frame, self.health):
            self.counts['tx_frames'] += 1
            self.bits_seen += worst_case_frame_bits(len(frame.data))
            return True
        if retry:
            self._retry[frame.arbitration_id] = frame
        return False

    # -- receiving --------------------------------------------------------------------------
    def _drain(self, now_s: float) -> bool:
        new_feedback = False
        for msg in self.rx.drain():
            self.counts['rx_frames'] += 1
            self.bits_seen += worst_case_frame_bits(min(len(msg.data), 8))
            if msg.is_error_frame:
                self._on_bus_change(self.health.on_error_frame(msg), now_s)
                continue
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
                continue
            self.counts['rx_valid'] += 1
            self._on_bus_change(self.health.on_data_frame(), now_s)
            new_feedback |= self._on_record(record, now_s)
        return new_feedback

    def _on_record(self, record, now_s: float) -> bool:
        if isinstance(record, proto.Feedback):
            module = self._by_node[record.node_id]
            module.feedback, module.feedback_s = record, now_s
            module.recent_feedback.pop(record.sync_echo, None)
            module.recent_feedback[record.sync_echo] = record
            while len(module.recent_feedback) > RECENT_FEEDBACK:
                module.recent_feedback.popitem(last=False)
            self._feedback_state(module, record.state, now_s)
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
                self._fault(now_s, f'{module.label} {module.fault_text}')
        elif isinstance(record, proto.Estop):
            if self.state is not BridgeState.ESTOP:
                self.emergency_stop(now_s, 'ESTOP frame from another node on the bus')
        elif isinstance(record, proto.Heartbeat):
            self.counts['rx_heartbeats'] += 1   # ours, looped back by SocketCAN's BCM
        else:
            self.counts['rx_other_host_frames'] += 1
        return False

    def _feedback_state(self, module: ModuleTrack, state: proto.ModuleState,
                        now_s: float) -> None:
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

    def _on_bus_change(self, change: str | None, now_s: float) -> None:
        if change == 'bus-off':
            self._event(Level.ERROR, 'CAN bus-off: the controller stopped transmitting')
            self._fault(now_s, 'CAN bus-off')
        elif change == 'recovered':
            self._event(Level.WARN, f'CAN bus recovered from bus-off '
                                    f'({self.health.recoveries} time(s))')

    # -- watchdogs --------------------------------------------------------------------------
    def _watch(self, now_s: float) -> None:
        if self.state in MOVING:
            age = now_s - self.last_command_s
            if age > self.settings.disable_timeout_s:
                self._disable(now_s, f'command timeout: no trajectory for {age:.2f} s',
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
                self.emergency_stop(now_s, 'a module reports ESTOP')
                return
            problems += [f'{m.label} not enabled ({m.reported_state.name})'
                         for m in self._servos if not m.stale
                         and m.reported_state is not proto.ModuleState.ENABLED]
        if problems:
            self._fault(now_s, '; '.join(problems))

    def _is_stale(self, module: ModuleTrack, now_s: float) -> bool:
        if module.joint is None:
            return now_s - module.status_s > self.settings.status_timeout_s
        return now_s - module.feedback_s > \
            self.settings.feedback_timeout_cycles * self.settings.period_s

    def _enable_blockers(self, now_s: float) -> list[str]:
        blockers = [f'{m.label} {"silent" if m.stale else m.fault_text}'
                    for m in self.modules if m.stale or m.fault_code is not proto.FaultCode.NONE]
        if self.health.state == 'bus-off':
            blockers.append('CAN bus-off')
        return blockers

    # -- transitions ------------------------------------------------------------------------
    def _enable(self, now_s: float, reason: str) -> None:
        self._retry.pop(proto.ESTOP_ID, None)
        self._send(self.protocol.enable_frame(True))
        # Start from where the joints are: enabling never jumps.
        self._setpoint_q = np.array([m.feedback.position for m in self._servos])
        self._setpoint_s = now_s
        self._enabled_s = now_s
        self._set_state(BridgeState.ENABLED, reason)

    def _disable(self, now_s: float, reason: str, allow_auto_enable: bool) -> None:
        self._send(self.protocol.enable_frame(False))
        self._trajectory = None
        self._auto_enable_allowed = allow_auto_enable
        self._set_state(BridgeState.DISABLED, reason, Level.WARN)

    def _fault(self, now_s: float, reason: str) -> None:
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
            try:
                self._heartbeat.modify_data(self.protocol.heartbeat_frame(HOST_STATE[state]))
            except (can.CanError, AttributeError, ValueError) as exc:
                self.health.on_send_error(can.CanOperationError(str(exc)))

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

    def diagnostics(self, now_s: float) -> list[DiagnosticItem]:
        """The bridge, the bus and every module, as diagnostic records (:mod:`.bridge_diagnostics`);
        warnings about dropped or malformed frames cover the time since the previous call."""
        return self._diagnostics.items(self, now_s)

    # -- shutdown ---------------------------------------------------------------------------
    def close(self) -> None:
        """Safe stop (disable the modules if they were moving), then release the bus."""
        if self._closed:
            return
        self._closed = True
        self.intake.close()
        if self.state in MOVING:
            send_without_blocking(self.bus, self.protocol.enable_frame(False), self.health)
        try:
            self._heartbeat.stop()
        except can.CanError:
            # The bus was shut down already (python-can then stops its periodic tasks,
            # and closing a SocketCAN BCM socket deletes the kernel's): nothing to stop.
            pass
        self.notifier.stop()
        self.bus.shutdown()
