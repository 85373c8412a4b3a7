"""The nine modules' firmware, emulated on the far side of a CAN bus (ROS-free).

Listens like the real modules (same DBC): SETPOINT frames are stored, SYNC
applies them to the body model and is answered at once by each servo module's
FEEDBACK; STATUS goes out every STATUS_PERIOD_S and at once when a module's
state changes (event-triggered, as CANopen devices send EMCY), so a watchdog
stop or an e-stop shows on the bus without waiting for the period. The
firmware watchdog stops an enabled module that has not seen a host heartbeat
for FIRMWARE_WATCHDOG_TIMEOUT_S; ESTOP brakes and latches until ENABLE.

Frames are handled on the Notifier thread (the reply latency is the point);
:meth:`EmulatorCore.tick` runs the watchdog, delayed replies and STATUS from
a timer. A lock keeps the two apart. Faults are injected with
:class:`FaultInjection`. Every state change is queued in ``events`` as text
(``module 3 watchdog stop``, ``module 3 e-stop``, ...) for the node to log.

The body model (:func:`make_body`) is what the joints are: ``'servo'``, each
module a PD servo on a fixed load (:class:`.servo_model.ServoBank`, the
default), or a plug-in body: ``'dynamics'``, all of them the joints of one
simulated snake (``snake_sim.emulator_body``, registered by snake_sim in the
entry-point group BODY_ENTRY_POINTS and loaded only when chosen).
"""
from __future__ import annotations

import collections
import dataclasses
import heapq
import importlib.metadata
import itertools
import math
import threading
import time

import can

from . import protocol as proto
from .canbus import BusConfig, BusHealth, ClosedOnExit, open_bus, send_without_blocking
from .diagnostics import DiagnosticItem, Level, item
from .servo_model import Drive, JointBody, ServoBank, ServoParams

UNUSED_ID_BASE = 0x1F0     # + node id: ids the DBC leaves free (corrupted-frame fault)
NOMINAL_BUS_VOLTAGE_V = 24.0
AMBIENT_TEMPERATURE_C = 30.0
TEMPERATURE_PER_TORQUE_C = 2.0   # degC per N*m, a crude copper-loss stand-in
FAULTED_STATUS = {proto.FaultCode.OVERTEMPERATURE: ('temperature', 95.0),
                  proto.FaultCode.UNDERVOLTAGE: ('bus_voltage', 9.0)}
# Body plug-ins (as python-can's interfaces register in can.interfaces): name ->
# factory(description, *, surface, physics_rate_hz) -> JointBody. The bridge never
# imports the simulator; snake_sim registers 'dynamics' (snake_sim.emulator_body).
BODY_ENTRY_POINTS = 'snake_hw_bridge.emulator_bodies'
DEFAULT_PHYSICS_RATE_HZ = 1000.0                 # Hz, a physics body's fixed step rate
PHYSICS_RATE_RANGE_HZ = (100.0, 5000.0)          # Hz; above, one core cannot keep up
# A SYNC's FEEDBACK is the body's at the SYNC's bus time stamp, back-dated from the
# handling time by at most this (s): beyond, the stamp is taken for a clock mismatch.
# The timer ticks advance the body only to this long before their time, so a SYNC
# handled late (a stalled Notifier thread on a loaded host) finds its instant not yet
# stepped past. With 20 ms, a burst of SYNCs handled together after a stall was
# sampled at instants ~1 ms apart while they had gone out a control period apart.
MAX_SAMPLE_BACKDATE_S = 0.25
# Answer latency: SYNC received (its bus time stamp) -> FEEDBACK sent, over the last
# LATENCY_WINDOW SYNCs. Real firmware answers within a fraction of a millisecond; the
# emulator's Notifier thread on a loaded host has been measured 96-350 ms late, so its
# diagnostics say how late it is (WARN beyond one 200 Hz control period).
LATENCY_WINDOW = 200
LATENCY_WARN_S = 0.005


def body_models() -> tuple[str, ...]:
    """The body models this installation offers: ``'servo'`` (built in) and every
    plug-in registered in the entry-point group BODY_ENTRY_POINTS (``'dynamics'``:
    snake_sim's simulated snake)."""
    return ('servo', *sorted(_body_plugins()))


def _body_plugins() -> dict:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=BODY_ENTRY_POINTS)
            if ep.name != 'servo'}


def make_body(model: str, description, *, surface: str | None = None,
              load_damping: float = 0.05, servo_substep_s: float = 5e-4,
              physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ) -> JointBody:
    """The emulated joints: ``'servo'`` (each on a fixed load with ``load_damping``
    N*m*s/rad) or a plug-in body (see :func:`body_models`), built by its entry point as
    ``factory(description, surface=surface, physics_rate_hz=physics_rate_hz)``:
    ``'dynamics'`` is one simulated snake on the description's surface ``surface``
    (None or '' = its default), stepped at ``physics_rate_hz`` Hz."""
    if model == 'servo':
        return ServoBank(description.n_joints,
                         ServoParams.from_description(description, damping=load_damping,
                                                      max_substep_s=servo_substep_s))
    plugins = _body_plugins()
    if model not in plugins:
        raise ValueError(f'body_model must be one of {", ".join(body_models())} (installed; '
                         f"'dynamics' comes with snake_sim), got {model!r}")
    low, high = PHYSICS_RATE_RANGE_HZ
    if not (isinstance(physics_rate_hz, (int, float)) and low <= physics_rate_hz <= high):
        raise ValueError(f'physics_rate_hz must be in [{low:g}, {high:g}] Hz, '
                         f'got {physics_rate_hz!r}')
    return plugins[model].load()(description, surface=surface, physics_rate_hz=physics_rate_hz)


@dataclasses.dataclass(frozen=True)
class FaultInjection:
    """Faults by CAN node id.

    silent: send nothing at all. corrupt: FEEDBACK replaced in turn by a truncated
    frame, an out-of-range STATE, and a frame on an unused id. delayed: FEEDBACK
    sent ``reply_delay_s`` late. faulted: report ``fault_code`` and refuse to enable.
    """
    silent: frozenset = frozenset()
    corrupt: frozenset = frozenset()
    delayed: frozenset = frozenset()
    reply_delay_s: float = 0.05
    faulted: frozenset = frozenset()
    fault_code: proto.FaultCode = proto.FaultCode.OVERCURRENT

    def check(self, node_ids) -> None:
        known = set(node_ids)
        for name in ('silent', 'corrupt', 'delayed', 'faulted'):
            unknown = set(getattr(self, name)) - known
            if unknown:
                raise ValueError(f'{name}: unknown node ids {sorted(unknown)}; '
                                 f'modules are {sorted(known)}')
        if not (math.isfinite(self.reply_delay_s) and self.reply_delay_s >= 0):
            raise ValueError(f'reply_delay_s must be >= 0 s, got {self.reply_delay_s}')
        if self.faulted and self.fault_code is proto.FaultCode.NONE:
            raise ValueError('fault_code must not be NONE when modules are faulted')


class _Receiver(can.Listener):
    def __init__(self, core: EmulatorCore):
        self.core = core

    def on_message_received(self, msg: can.Message) -> None:
        self.core.on_message(msg)

    def on_error(self, exc: Exception) -> None:
        self.core.counts['rx_errors'] += 1


class EmulatorCore(ClosedOnExit):
    """All modules of a description behind one bus.

    clock: monotonic seconds; injected so tests can control the watchdog.
    wall_clock: the clock of the frames' bus time stamps (s, epoch; default time.time).
        A SYNC is answered with the body at its bus time when the two clocks run
        together: the default pair, or a clock given with its wall clock.
    watchdog_timeout_s: the firmware's; only tests on a loaded machine lengthen it.
    status_period_s: s between a module's STATUS frames (the firmware's is
    proto.STATUS_PERIOD_S); only a slow test machine lengthens it, to save CPU.
    body: the joints (a JointBody, see :func:`make_body`); default a ServoBank
    with ``servo`` (default from the description). Kept as ``servos``.
    threaded: frames are handled on a Notifier thread as they arrive (the default, as
    firmware answers); False: only when :meth:`handle_received` is called (lock step).
    """

    def __init__(self, bus: can.BusABC, description, faults: FaultInjection | None = None,
                 clock=time.monotonic, servo: ServoParams | None = None,
                 watchdog_timeout_s: float = proto.FIRMWARE_WATCHDOG_TIMEOUT_S,
                 body: JointBody | None = None,
                 status_period_s: float = proto.STATUS_PERIOD_S, wall_clock=None,
                 threaded: bool = True):
        if not (math.isfinite(status_period_s) and status_period_s > 0):
            raise ValueError(f'status_period_s must be > 0 s, got {status_period_s!r}')
        self.bus = bus
        self.watchdog_timeout_s = watchdog_timeout_s
        self.status_period_s = status_period_s
        self.protocol = proto.Protocol.for_description(description)
        self.node_ids = self.protocol.node_ids
        self.joint_names = tuple(description.joint_names)
        self._servo_index = {node: k for k, node in enumerate(self.protocol.servo_node_ids)}
        if body is None:
            body = ServoBank(len(self._servo_index),
                             servo or ServoParams.from_description(description))
        elif servo is not None:
            raise ValueError('servo parameters are for the default body; give servo or body')
        if len(body.q) != len(self._servo_index):
            raise ValueError(f'the body has {len(body.q)} joints, the modules '
                             f'{len(self._servo_index)}')
        self.servos = body
        self.states = {node: proto.ModuleState.DISABLED for node in self.node_ids}
        self._clock = clock
        self._wall_clock = wall_clock or time.time   # of can.Message.timestamp (s, epoch)
        # A SYNC's bus time stamp says when it was sent only if this clock runs with the
        # wall clock: the real pair, or a test's own pair (a hand-driven clock alone: no).
        self._backdates = wall_clock is not None or clock is time.monotonic
        self.latencies_s: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self._lock = threading.RLock()
        self.counts = collections.Counter()
        self.health = BusHealth()
        self.events: collections.deque[tuple[Level, str]] = collections.deque(maxlen=512)
        self.faults = FaultInjection()
        self.set_faults(faults or FaultInjection())
        self._pending: dict[int, tuple[float, float]] = {}   # servo index -> (rad, rad/s)
        self._heartbeat_s = -math.inf
        self._updated_s = clock()
        self._status_s = -math.inf
        self._delayed: list[tuple[float, int, can.Message]] = []
        self._sequence = itertools.count()
        self._corruption = itertools.cycle(('truncated', 'out_of_range', 'unused_id'))
        self.last_sync = -1
        self._closed = False
        # threaded=False (lock step): no thread reads the bus; handle_received() does.
        self.notifier = can.Notifier(bus, [_Receiver(self)], timeout=0.05) if threaded else None

    @classmethod
    def open(cls, config: BusConfig, description, faults: FaultInjection | None = None,
             **kwargs) -> EmulatorCore:
        return cls(open_bus(config), description, faults, **kwargs)

    def base_motion(self):
        """The body's ``base_link`` pose and velocity (see JointBody.base_motion), or None."""
        with self._lock:
            return self.servos.base_motion()

    @property
    def last_heartbeat_s(self) -> float:
        """s (the emulator's clock) when the last host heartbeat arrived, -inf before."""
        with self._lock:
            return self._heartbeat_s

    def set_faults(self, faults: FaultInjection) -> None:
        """Change the injected faults (a cleared fault leaves the module disabled)."""
        faults.check(self.node_ids)
        with self._lock:
            for node in set(self.faults.faulted) - set(faults.faulted):
                self.states[node] = proto.ModuleState.DISABLED
                self._event(Level.OK, f'module {node} fault cleared')
            self.faults = faults
            self._apply_faults()

    # -- frames from the host (Notifier thread) -----------------------------------------
    def handle_received(self) -> int:
        """Handle every frame waiting on the bus, on this thread (an emulator opened with
        ``threaded=False``); returns how many."""
        handled = 0
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.on_message(msg)
            handled += 1
        return handled

    def on_message(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        try:
            record = self.protocol.decode(msg)
        except proto.FrameError:
            self.counts['invalid_frames'] += 1
            return
        with self._lock:
            now = self._clock()
            if isinstance(record, proto.Heartbeat):
                self._heartbeat_s = now
            elif isinstance(record, proto.Setpoints):
                for joint, value in record.joints.items():
                    self._pending[joint - 1] = value
                self.counts['setpoint_frames'] += 1
            elif isinstance(record, proto.Sync):
                late_s = 0.0
                if msg.timestamp > 0:   # stamped by the bus on reception
                    late_s = max(self._wall_clock() - msg.timestamp, 0.0)
                    self.latencies_s.append(late_s)
                backdate = min(late_s, MAX_SAMPLE_BACKDATE_S) if self._backdates else 0.0
                self._on_sync(record.counter, now, now - backdate)
            elif isinstance(record, proto.Enable):
                self._on_enable(record.on, now)
            elif isinstance(record, proto.Estop):
                self._on_estop()
            else:
                self.counts['ignored_frames'] += 1

    def _on_sync(self, counter: int, now: float, sync_s: float) -> None:
        """SYNC ``counter`` handled at ``now``, on the bus at ``sync_s`` (s, this clock).

        The FEEDBACK is the body's at the SYNC's instant, as firmware latches its encoder
        on the SYNC: the body is advanced to it (not to the handling time), and what lies
        between the body's state and that instant (a fraction of a physics step, or the
        stretch a tick advanced it past) is carried along the joint speeds, for the
        positions and for the end of the interval the means cover."""
        self._advance(max(sync_s, self._updated_s))
        offset_s = sync_s - self._updated_s + self.servos.state_lag_s
        positions = self.servos.q + self.servos.dq * offset_s
        velocities, torques = self.servos.interval_means.take_at(offset_s, self.servos.dq,
                                                                 self.servos.tau)
        for k, value in self._pending.items():
            if self.states[self.protocol.servo_node_ids[k]] is proto.ModuleState.ENABLED:
                self.servos.set_reference(k, *value)
        self._pending.clear()
        self.last_sync = counter
        self.counts['syncs'] += 1
        # Position at the SYNC, velocity and torque over the interval since the last
        # (the DBC's FEEDBACK; snake_description.interval_means says why).
        for node, k in self._servo_index.items():
            if node in self.faults.silent:
                continue
            frame = self.protocol.feedback_frame(
                node, float(positions[k]), float(velocities[k]), float(torques[k]),
                self.states[node], counter)
            if node in self.faults.corrupt:
                frame = self._corrupted(node, frame)
            if node in self.faults.delayed:
                heapq.heappush(self._delayed, (now + self.faults.reply_delay_s,
                                               next(self._sequence), frame))
            else:
                self._send(frame)

    def _corrupted(self, node: int, frame: can.Message) -> can.Message:
        kind = next(self._corruption)
        self.counts[f'corrupted_{kind}'] += 1
        if kind == 'truncated':
            return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False,
                               data=frame.data[:5])
        if kind == 'out_of_range':
            k = self._servo_index[node]
            return self.protocol.feedback_frame(node, float(self.servos.q[k]), 0.0, 0.0,
                                                255, self.last_sync, strict=False)
        return can.Message(arbitration_id=UNUSED_ID_BASE + node, is_extended_id=False,
                           data=frame.data)

    def _on_enable(self, on: bool, now: float) -> None:
        heartbeat_fresh = now - self._heartbeat_s <= self.watchdog_timeout_s
        for node in self.node_ids:
            state = self.states[node]
            if not on:
                if state is proto.ModuleState.ENABLED:
                    self._set(node, proto.ModuleState.DISABLED, Drive.LIMP, 'disabled')
            elif node in self.faults.faulted or state is proto.ModuleState.ENABLED:
                continue
            elif not heartbeat_fresh:
                self._event(Level.WARN, f'module {node} enable refused: no host heartbeat')
            else:
                if node in self._servo_index:
                    self.servos.hold(self._servo_index[node])
                self._set(node, proto.ModuleState.ENABLED, Drive.ACTIVE, 'enabled')

    def _on_estop(self) -> None:
        for node in self.node_ids:
            if self.states[node] not in (proto.ModuleState.ESTOP, proto.ModuleState.FAULT):
                self._set(node, proto.ModuleState.ESTOP, Drive.BRAKE, 'e-stop', Level.WARN)

    # -- periodic work (timer thread) -----------------------------------------------------
    def tick(self, now: float | None = None) -> None:
        """Watchdog, delayed replies and STATUS frames; call every EMULATOR_TICK_PERIOD_S."""
        with self._lock:
            now = self._clock() if now is None else now
            # Not past the instant of a SYNC that may still be in flight (see
            # MAX_SAMPLE_BACKDATE_S); the SYNCs advance the body while they come.
            self._advance(now - MAX_SAMPLE_BACKDATE_S if self._backdates else now)
            if now - self._heartbeat_s > self.watchdog_timeout_s:
                for node in self.node_ids:
                    if self.states[node] is proto.ModuleState.ENABLED:
                        self._set(node, proto.ModuleState.WATCHDOG_STOP, Drive.LIMP,
                                  'watchdog stop', Level.WARN)
            self._apply_faults()
            while self._delayed and self._delayed[0][0] <= now:
                self._send(heapq.heappop(self._delayed)[2])
            if now - self._status_s >= self.status_period_s:
                self._status_s = now
                for node in self.node_ids:
                    if node not in self.faults.silent:
                        self._send(self._status_frame(node))

    def _status_frame(self, node: int) -> can.Message:
        k = self._servo_index.get(node)
        torque = abs(float(self.servos.tau[k])) if k is not None else 0.0
        values = {'bus_voltage': NOMINAL_BUS_VOLTAGE_V,
                  'temperature': AMBIENT_TEMPERATURE_C + TEMPERATURE_PER_TORQUE_C * torque}
        code = proto.FaultCode.NONE
        if node in self.faults.faulted:
            code = self.faults.fault_code
            key, value = FAULTED_STATUS.get(code, (None, None))
            if key:
                values[key] = value
        return self.protocol.status_frame(node, values['bus_voltage'], values['temperature'],
                                          code, self.states[node])

    def _apply_faults(self) -> None:
        for node in self.faults.faulted:
            if self.states[node] is not proto.ModuleState.FAULT:
                self._set(node, proto.ModuleState.FAULT, Drive.LIMP,
                          f'fault {self.faults.fault_code.name}', Level.ERROR)

    def _advance(self, now: float) -> None:
        """The body to ``now`` (s, this clock); never back: a tick given an older time
        (LoopbackRig's, its cycle's start) set the body's clock back before, and the next
        SYNC stepped that stretch twice (the body ran 0.9 % fast, its FEEDBACK's mean
        velocities times their intervals fell 1.4 % short of the displacements)."""
        if now <= self._updated_s:
            return
        # A long gap (a paused process) is not integrated in one go; the ticks' hold-back
        # is (the first SYNC after a pause of the SYNCs steps it).
        self.servos.advance(min(now - self._updated_s, MAX_SAMPLE_BACKDATE_S + 0.1))
        self._updated_s = now

    def _set(self, node: int, state: proto.ModuleState, drive: Drive, text: str,
             level: Level = Level.OK) -> None:
        changed = self.states[node] is not state
        self.states[node] = state
        if node in self._servo_index:
            self.servos.set_drive(self._servo_index[node], drive)
        self._event(level, f'module {node} {text}')
        if changed and node not in self.faults.silent:
            self._send(self._status_frame(node))

    def _send(self, frame: can.Message) -> None:
        if send_without_blocking(self.bus, frame, self.health):
            self.counts['tx_frames'] += 1

    def _event(self, level: Level, text: str) -> None:
        self.events.append((level, text))

    # -- outputs ---------------------------------------------------------------------------
    def diagnostics(self) -> list[DiagnosticItem]:
        with self._lock:
            now = self._clock()
            items = []
            for node in self.node_ids:
                k = self._servo_index.get(node)
                state = self.states[node]
                injected = [name for name in ('silent', 'corrupt', 'delayed', 'faulted')
                            if node in getattr(self.faults, name)]
                level = Level.ERROR if state is proto.ModuleState.FAULT else (
                    Level.WARN if state in (proto.ModuleState.ESTOP,
                                            proto.ModuleState.WATCHDOG_STOP) else Level.OK)
                values = [('node_id', node), ('state', state.name),
                          ('joint', self.joint_names[k] if k is not None else ''),
                          ('injected_faults', ','.join(injected)),
                          ('heartbeat_age_s', f'{now - self._heartbeat_s:.3f}'),
                          ('syncs', self.counts['syncs'])]
                if k is not None:
                    values += [('position_rad', f'{self.servos.q[k]:.4f}'),
                               ('velocity_rad_s', f'{self.servos.dq[k]:.3f}'),
                               ('torque_nm', f'{self.servos.tau[k]:.3f}')]
                items.append(item(f'module {node}', level, state.name, f'emulated node {node}',
                                  values))
            return [self._latency_item(), *items]

    def _latency_item(self) -> DiagnosticItem:
        """How late the emulator answers SYNC (the firmware's answer is immediate)."""
        lat = sorted(self.latencies_s)
        # The body's own account of its input work: what /joint_states' power should average to.
        account = self.servos.interval_means
        body = [('body_work_j', f'{account.work_j:.6f}'), ('body_time_s', f'{account.time_s:.6f}')]
        if not lat:
            return item('module emulator', Level.OK, 'no SYNC answered yet', 'emulator',
                        [('answer_latency_window', 0), *body])
        mean, worst = sum(lat) / len(lat), lat[-1]
        p95 = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
        level = Level.WARN if worst > LATENCY_WARN_S else Level.OK
        message = (f'answers SYNC {1e3 * mean:.1f} ms late on average, {1e3 * worst:.1f} ms '
                   f'at worst (last {len(lat)} SYNCs)')
        if level is Level.WARN:
            message += f': slower than the firmware (beyond {1e3 * LATENCY_WARN_S:g} ms)'
        values = [('answer_latency_window', len(lat)),
                  ('answer_latency_last_ms', f'{1e3 * self.latencies_s[-1]:.2f}'),
                  ('answer_latency_mean_ms', f'{1e3 * mean:.2f}'),
                  ('answer_latency_p95_ms', f'{1e3 * p95:.2f}'),
                  ('answer_latency_max_ms', f'{1e3 * worst:.2f}'), *body]
        return item('module emulator', level, message, 'emulator', values)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.notifier is not None:
            self.notifier.stop()
        self.bus.shutdown()

