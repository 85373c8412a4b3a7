"""The bridge between joint trajectories and the modules' CAN frames (ROS-free).

:class:`BridgeCore` is a shell around :class:`~.bridge_machine.BridgeMachine` (every
decision: states, watchdogs, which frames go out, what FEEDBACK means): it turns what
happens (a control cycle, a frame read, a trajectory, a service call) into the
machine's events and carries out the frames it answers with through a
:class:`BridgeIO`, telling the machine whether each went out. One :meth:`BridgeCore.step`
per control cycle takes the trajectories prepared since the last one, reads what the
modules sent (queued by python-can's Notifier thread), then runs the watchdogs
(:class:`Watch`) and the cycle's sending (:class:`Tick`). Services and trajectories
arrive between steps on the same thread; trajectory messages are prepared on the
intake thread. The node only translates messages.
"""
from __future__ import annotations

import collections
import dataclasses
from typing import Callable

import can

from . import protocol as proto
from .bridge_diagnostics import BridgeDiagnostics
from .bridge_machine import (  # noqa: F401  (constants defined here before the split)
    HOST_STATE,
    STAMP_SKEW_WARN_S,
    STAMP_WARN_PERIOD_S,
    UNCONFIRMED_FEEDBACK_STATES,
    BridgeMachine,
    EnableRequest,
    EstopRequest,
    FrameReceived,
    FrameSent,
    HeartbeatChange,
    Tick,
    TrajectoryReady,
    TrajectoryRefused,
    Watch,
)
from .bridge_state import (  # noqa: F401  (BridgeSettings, JointStateSample: this module's API too)
    LATE_FEEDBACK_CYCLES,
    MOVING,
    BridgeSettings,
    BridgeState,
    JointStateSample,
)
from .canbus import (
    SEND_ERRORS,
    BoundedRxQueue,
    BusConfig,
    BusHealth,
    ClosedOnExit,
    counted_send,
    open_bus,
    start_periodic,
)
from .diagnostics import DiagnosticItem
from .trajectory import (
    TooManyPoints,
    Trajectory,
    TrajectoryRejected,
    check_point_count,
    make_trajectory,
)
from .trajectory_intake import TrajectoryIntake


class BridgeIO(ClosedOnExit):
    """The bridge's bus I/O: public methods with one contract over private hooks a
    transport implements, as python-can's ``BusABC.recv`` over ``_recv_internal``.

    :meth:`send` never blocks and never raises: it says whether the frame went out and
    counts why not in ``health``. health: the machine's, shared with the periodic sender.
    """

    def __init__(self, health: BusHealth):
        self.health = health

    def send(self, frame: can.Message) -> bool:
        """Put ``frame`` on the bus now, or count why not (False)."""
        return counted_send(lambda: self._send_frame(frame), self.health)

    def receive(self) -> list[can.Message]:
        """The frames read since the last call, oldest first, without blocking."""
        return self._receive_frames()

    def set_heartbeat(self, frame: can.Message) -> None:
        """Send ``frame`` as the periodic heartbeat from now on (failures are counted)."""
        try:
            self._set_heartbeat(frame)
        except (*SEND_ERRORS, AttributeError) as exc:
            self.health.on_send_error(can.CanOperationError(str(exc)))

    # The hooks: raise on failure, never block.
    def _send_frame(self, frame: can.Message) -> None:
        raise NotImplementedError

    def _receive_frames(self) -> list[can.Message]:
        raise NotImplementedError

    def _set_heartbeat(self, frame: can.Message) -> None:
        raise NotImplementedError


class PythonCanIO(BridgeIO):
    """BridgeIO on a python-can bus, which it owns from here on (``close`` shuts it down).

    A Notifier thread queues what the bus reads (bounded: a stalled loop costs frames,
    not memory); the heartbeat is a periodic task (SocketCAN's broadcast manager where
    the backend has one, see canbus.start_periodic).
    """

    def __init__(self, bus: can.BusABC, health: BusHealth, heartbeat: can.Message,
                 rx_queue_size: int):
        super().__init__(health)
        self.bus = bus
        self.rx = BoundedRxQueue(rx_queue_size)
        self._heartbeat = start_periodic(bus, heartbeat, proto.HEARTBEAT_PERIOD_S, health)
        self.notifier = can.Notifier(bus, [self.rx], timeout=0.05)
        self._closed = False

    def _send_frame(self, frame: can.Message) -> None:
        self.bus.send(frame, timeout=0.0)

    def _receive_frames(self) -> list[can.Message]:
        return self.rx.drain()

    def _set_heartbeat(self, frame: can.Message) -> None:
        self._heartbeat.modify_data(frame)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._heartbeat.stop()
        except can.CanError:
            # The bus was shut down already (python-can then stops its periodic tasks,
            # and closing a SocketCAN BCM socket deletes the kernel's): nothing to stop.
            pass
        self.notifier.stop()
        self.bus.shutdown()


def carry_out(machine: BridgeMachine, event, now_s: float, io: BridgeIO,
              clock: Callable[[], float] | None = None):
    """The machine's reaction to ``event`` at ``now_s`` (s), carried out through ``io``;
    returns the event's reply. Each frame's fate goes back to the machine at once, at
    ``clock()`` (s, when it went out; ``now_s`` if None), and what it answers goes out
    next (the cycle's next setpoint, then its SYNC)."""
    reaction = machine.handle(event, now_s)
    outputs = collections.deque(reaction.outputs)
    while outputs:
        output = outputs.popleft()
        if isinstance(output, HeartbeatChange):
            io.set_heartbeat(output.frame)
            continue
        sent = io.send(output.frame)
        sent_s = now_s if clock is None else clock()
        outputs.extendleft(reversed(machine.handle(FrameSent(output, sent), sent_s).outputs))
    return reaction.reply



@dataclasses.dataclass(frozen=True)
class TrajectoryJob:
    """A received trajectory message, to be prepared off the control loop.

    fields: () -> (joint names, times s, positions rows, velocities rows, stamp s or
    None), the message conversion (conversions.trajectory_fields_from_cdr);
    received_s: s, node clock, when it arrived (its start if the stamp is zero).
    """
    fields: Callable[[], tuple]
    received_s: float


def _machine_attribute(name: str) -> property:
    return property(lambda core: getattr(core.machine, name),
                    doc=f'The state machine\'s ``{name}`` (see BridgeMachine).')


class BridgeCore(ClosedOnExit):
    """Trajectories -> SETPOINT + SYNC frames; FEEDBACK/STATUS -> joint states, diagnostics.

    bus: any python-can bus; the core owns it from here on (``close`` shuts it down).
    description: the robot (joint names, limits, node ids). Times are s, node clock.
    clock: () -> s, that clock (the node's), read when each frame goes out: a SYNC goes
    out after its cycle's other work (frames read, the watchdogs, the setpoints; longer in a
    stall) and the modules sample
    when it arrives, so its joint state is stamped with that time, not the cycle's
    start. None (times driven by hand): the ``now_s`` the caller gives.
    """

    def __init__(self, bus: can.BusABC, description, settings: BridgeSettings | None = None,
                 config: BusConfig | None = None, clock: Callable[[], float] | None = None,
                 io: Callable[..., BridgeIO] = PythonCanIO):
        self.config = config
        self.clock = clock
        self.machine = BridgeMachine(description, settings)
        self.io = io(bus, self.machine.health, self.machine.heartbeat_frame(),
                     self.machine.settings.rx_queue_size)
        self._diagnostics = BridgeDiagnostics()
        self._closed = False
        self.intake = TrajectoryIntake(self._prepare)

    @classmethod
    def open(cls, config: BusConfig, description, settings: BridgeSettings | None = None,
             clock: Callable[[], float] | None = None, io: Callable[..., BridgeIO] = PythonCanIO):
        """Open the bus of ``config`` and build the core on it; ``io(bus, health, heartbeat
        frame, rx queue size)`` makes its BridgeIO (default :class:`PythonCanIO`)."""
        return cls(open_bus(config), description, settings, config, clock, io)

    # What callers read of the machine (diagnostics, tests, the node).
    state = _machine_attribute('state')
    reason = _machine_attribute('reason')
    counts = _machine_attribute('counts')
    events = _machine_attribute('events')
    modules = _machine_attribute('modules')
    health = _machine_attribute('health')
    protocol = _machine_attribute('protocol')
    joint_names = _machine_attribute('joint_names')
    loop_rate = _machine_attribute('loop_rate')
    last_sync = _machine_attribute('last_sync')
    last_setpoints = _machine_attribute('last_setpoints')
    last_command_s = _machine_attribute('last_command_s')
    last_rejection = _machine_attribute('last_rejection')
    last_rx_error = _machine_attribute('last_rx_error')
    last_stamp_skew_s = _machine_attribute('last_stamp_skew_s')
    bits_seen = _machine_attribute('bits_seen')
    bus = property(lambda core: core.io.bus, doc='The python-can bus.')
    rx = property(lambda core: core.io.rx, doc='The received-frame queue.')
    notifier = property(lambda core: core.io.notifier,
                        doc="python-can's Notifier (None on an IO that reads the bus itself).")

    @property
    def settings(self) -> BridgeSettings:
        return self.machine.settings

    @settings.setter
    def settings(self, settings: BridgeSettings) -> None:
        self.machine.settings = settings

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
            self._run(TrajectoryRefused(exc), now_s)
            raise
        return self._run(TrajectoryReady(trajectory, now_s), now_s)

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
            self._run(TrajectoryRefused(exc), received_s)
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
        return self.machine.take_rejections()

    def enable(self, on: bool, now_s: float) -> tuple[bool, str]:
        """The ~/enable service: (success, message)."""
        return self._run(EnableRequest(on), now_s)

    def emergency_stop(self, now_s: float, reason: str = 'e-stop service',
                       source: proto.EstopSource = proto.EstopSource.OPERATOR) -> str:
        """Send ESTOP at once (repeated while latched) and latch until enable(True)."""
        return self._run(EstopRequest(reason, source), now_s)

    # -- the control cycle ------------------------------------------------------------------
    def step(self, now_s: float) -> bool:
        """One control cycle starting at ``now_s`` (s); True if new feedback arrived."""
        for job, result in self.intake.take():
            self._run(TrajectoryRefused(result) if isinstance(result, TrajectoryRejected)
                      else TrajectoryReady(result, job.received_s), now_s)
        new_feedback = False
        for frame in self.io.receive():
            new_feedback |= self._run(FrameReceived(frame), now_s)
        self._run(Watch(), now_s)
        self._run(Tick(), now_s)
        return new_feedback

    def _run(self, event, now_s: float):
        return carry_out(self.machine, event, now_s, self.io, self.clock)

    # -- outputs ----------------------------------------------------------------------------
    def joint_state(self) -> JointStateSample:
        """The newest joint state (:meth:`BridgeMachine.joint_states_since`)."""
        return self.machine.joint_state()

    def joint_states_since(self, stamp_s: float) -> list[JointStateSample]:
        """The joint states newer than ``stamp_s`` (s), oldest first, one per SYNC
        answered by every fresh module (:meth:`BridgeMachine.joint_states_since`)."""
        return self.machine.joint_states_since(stamp_s)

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
        for frame in self.machine.shutdown_frames():
            self.io.send(frame)
        self.io.close()
