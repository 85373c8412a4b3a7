"""Bridge core, module emulator and a bus monitor on one bus (tests, benchmark).

On ``virtual`` all three live in this process; on ``socketcan``/``vcan0`` the
same rig talks through the kernel. The control loop is paced at the control
rate like the node's timer; feedback comes back asynchronously, as on a robot.
"""
from __future__ import annotations

import time
import uuid

import can

from .bridge import BridgeCore, BridgeSettings
from .canbus import BusConfig, ClosedOnExit, open_bus
from .emulator import EmulatorCore, FaultInjection
from .protocol import SYNC_ID


class SimulatedClock:
    """A clock the test moves by hand (``clock.now += dt``): the ``clock`` argument of the
    bridge and emulator cores, so a rig runs in lock step on any machine load."""

    def __init__(self, now: float = 1000.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


def virtual_config(bitrate: int = 1_000_000) -> BusConfig:
    """A virtual bus of its own (channel names are process-global)."""
    return BusConfig('virtual', f'snake-loopback-{uuid.uuid4().hex[:12]}', bitrate)


class LoopbackRig(ClosedOnExit):
    def __init__(self, config: BusConfig, description, settings: BridgeSettings | None = None,
                 faults: FaultInjection | None = None, **emulator_options):
        self.config = config
        self.description = description
        self.emulator = EmulatorCore.open(config, description, faults, **emulator_options)
        self.monitor_bus = open_bus(config)
        self.monitor = can.BufferedReader()
        self._monitor_notifier = can.Notifier(self.monitor_bus, [self.monitor], timeout=0.05)
        # The emulator's clock (a test's SimulatedClock) or the wall's, as cycle() runs.
        self.bridge = BridgeCore.open(config, description, settings,
                                      clock=emulator_options.get('clock', time.monotonic))
        self.period_s = self.bridge.settings.period_s
        self.cycle_times: list[float] = []     # s, the now_s of every cycle run
        self._monitor_sync = -1                # SYNC_COUNTER of the last SYNC monitored

    def cycle(self, now_s: float | None = None) -> None:
        """One bridge control cycle and one emulator tick."""
        now_s = time.monotonic() if now_s is None else now_s
        self.cycle_times.append(now_s)
        self.bridge.step(now_s)
        self.emulator.tick(now_s)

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
        self._monitor_notifier.stop()
        self.monitor_bus.shutdown()

