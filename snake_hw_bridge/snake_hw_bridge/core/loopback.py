"""Bridge core, module emulator and a bus monitor on one bus (tests, benchmark).

On ``virtual`` all three live in this process; on ``socketcan``/``vcan0`` the
same rig talks through the kernel. The control loop is paced at the control
rate like the node's timer; feedback comes back asynchronously, as on a robot.

On a :class:`SimulatedClock` the rig runs in lock step instead: no thread reads a
bus or sends the heartbeat, and each :meth:`LoopbackRig.cycle` hands every frame
to its receiver in order (bridge, then emulator, then monitor), so what the bridge
sees in a cycle is the emulator's answer to the previous one, whatever the load.
"""
from __future__ import annotations

import functools
import time
import uuid

import can

from .bridge import BridgeCore, BridgeIO, BridgeSettings
from .canbus import BoundedRxQueue, BusConfig, BusHealth, ClosedOnExit, open_bus
from .emulator import EmulatorCore, FaultInjection
from .protocol import HEARTBEAT_PERIOD_S, SYNC_ID


class SimulatedClock:
    """A clock the test moves by hand (``clock.now += dt``): the ``clock`` argument of the
    bridge and emulator cores, so a rig runs in lock step on any machine load."""

    def __init__(self, now: float = 1000.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


class LockstepIO(BridgeIO):
    """BridgeIO on a python-can bus with no thread: frames are read from the bus when
    the bridge asks for them, and the heartbeat goes out when :meth:`send_heartbeat_due`
    finds it due on ``clock`` (s), as the periodic task would on the wall clock."""

    def __init__(self, bus: can.BusABC, health: BusHealth, heartbeat: can.Message,
                 rx_queue_size: int, clock):
        super().__init__(health)
        self.bus = bus
        self.rx = BoundedRxQueue(rx_queue_size)   # the same drop rule as the threaded IO
        self.notifier = None
        self._clock = clock
        self._heartbeat = heartbeat
        self._heartbeat_s = -float('inf')
        self._closed = False

    def send_heartbeat_due(self) -> None:
        now = self._clock()
        # (a tolerance: a period of cycles summed in floating point falls a hair short)
        if now - self._heartbeat_s >= HEARTBEAT_PERIOD_S - 1e-9:
            self._heartbeat_s = now
            self.send(self._heartbeat)

    def _send_frame(self, frame: can.Message) -> None:
        self.bus.send(frame, timeout=0.0)

    def _receive_frames(self) -> list[can.Message]:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.rx.on_message_received(msg)
        return self.rx.drain()

    def _set_heartbeat(self, frame: can.Message) -> None:
        self._heartbeat = frame

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.bus.shutdown()


def virtual_config(bitrate: int = 1_000_000) -> BusConfig:
    """A virtual bus of its own (channel names are process-global)."""
    return BusConfig('virtual', f'snake-loopback-{uuid.uuid4().hex[:12]}', bitrate)


class LoopbackRig(ClosedOnExit):
    def __init__(self, config: BusConfig, description, settings: BridgeSettings | None = None,
                 faults: FaultInjection | None = None, **emulator_options):
        self.config = config
        self.description = description
        # The emulator's clock (a test's SimulatedClock) or the wall's, as cycle() runs.
        clock = emulator_options.get('clock', time.monotonic)
        self.lockstep = isinstance(clock, SimulatedClock)
        self.emulator = EmulatorCore.open(config, description, faults, threaded=not self.lockstep,
                                          **emulator_options)
        self.monitor_bus = open_bus(config)
        self.monitor = can.BufferedReader()
        self._monitor_notifier = None if self.lockstep else can.Notifier(
            self.monitor_bus, [self.monitor], timeout=0.05)
        io = functools.partial(LockstepIO, clock=clock) if self.lockstep else None
        self.bridge = BridgeCore.open(config, description, settings, clock=clock,
                                      **({'io': io} if io else {}))
        self.period_s = self.bridge.settings.period_s
        self.cycle_times: list[float] = []     # s, the now_s of every cycle run
        self._monitor_sync = -1                # SYNC_COUNTER of the last SYNC monitored

    def cycle(self, now_s: float | None = None) -> None:
        """One bridge control cycle and one emulator tick."""
        now_s = time.monotonic() if now_s is None else now_s
        self.cycle_times.append(now_s)
        if self.lockstep:
            self.bridge.io.send_heartbeat_due()
        self.bridge.step(now_s)
        if self.lockstep:
            self.emulator.handle_received()
        self.emulator.tick(now_s)
        if self.lockstep:
            while (msg := self.monitor_bus.recv(timeout=0.0)) is not None:
                self.monitor.on_message_received(msg)

    def run_until(self, predicate, timeout_s: float) -> bool:
        """Run paced cycles until ``predicate()`` holds (True) or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        next_cycle = time.monotonic()
        while not predicate():
            now = time.monotonic()
            if now > deadline:
                return False
            if now < next_cycle:
                time.sleep(next_cycle - now)    # pacing at the control rate, not waiting
                continue
            # Like a ROS timer, a late loop skips the cycles it missed.
            next_cycle = max(next_cycle + self.period_s, now)
            self.cycle(now)
        return True

    def run_for(self, duration_s: float) -> None:
        """Run paced cycles for ``duration_s`` seconds."""
        end = time.monotonic() + duration_s
        self.run_until(lambda: time.monotonic() >= end, duration_s + 1.0)

    def monitored(self, timeout_s: float = 1.0) -> list[can.Message]:
        """Frames the monitor has seen since the last call, up to and including the
        last SYNC the bridge sent (waited for, so no cycle is cut in half)."""
        frames = []
        last_sync = self.bridge.last_sync
        caught_up = last_sync in (-1, self._monitor_sync)
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.monitor.get_message(timeout=0.0 if caught_up else 0.01)
            if msg is None:
                if caught_up or time.monotonic() > deadline:
                    return frames
                continue
            frames.append(msg)
            if msg.arbitration_id == SYNC_ID and not msg.is_error_frame:
                self._monitor_sync = self.bridge.protocol.decode(msg).counter
                caught_up = caught_up or self._monitor_sync == last_sync

    def inject(self, msg: can.Message) -> None:
        """Send a frame from the monitor's node (to the bridge and the emulator)."""
        self.monitor_bus.send(msg, timeout=1.0)

    def close(self) -> None:
        self.bridge.close()
        self.emulator.close()
        if self._monitor_notifier is not None:
            self._monitor_notifier.stop()
        self.monitor_bus.shutdown()

