"""The starter's view of the running ROS graph: an rclpy node that reads /diagnostics
and /clock (:class:`StackView`, plain data) and calls the gait's ``~/enable``.
"""
from __future__ import annotations

import dataclasses
import math
import time

from snake_bringup import stacks

from .supervisor import STOP, Child, StartError, check_alive

STARTUP_TIMEOUT_S = 60.0
SIM_STATUS = 'snake_sim: sim_node'
MONITOR_STATUS = 'snake_gait: energy_monitor'


def enable_service(spec: stacks.NodeSpec) -> str:
    return '/' + spec.name + '/enable'



@dataclasses.dataclass
class StackView:
    """What the starter learns from /diagnostics: the latest key values per status."""
    latest: dict = dataclasses.field(default_factory=dict)      # status name -> {key: str}
    sim_pace: list = dataclasses.field(default_factory=list)    # (wall s received, sim s)
    sim_time_s: float = math.nan                                # latest /clock, s

    def on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def on_diagnostics(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.latest[status.name] = values
            if status.name == SIM_STATUS and 'sim_time_s' in values:
                self.sim_pace.append((time.monotonic(), _number(values['sim_time_s'])))

    def real_time_factor(self, since_wall_s: float = -math.inf) -> float:
        """Simulated s per wall s between the first sim status after ``since_wall_s``
        (time.monotonic()) and the last one."""
        pace = [p for p in self.sim_pace if p[0] >= since_wall_s]
        if len(pace) < 2 or pace[-1][0] <= pace[0][0]:
            return math.nan
        return (pace[-1][1] - pace[0][1]) / (pace[-1][0] - pace[0][0])

    def value(self, status: str, key: str) -> float:
        return _number(self.latest.get(status, {}).get(key))

    def progress_text(self) -> str:
        parts = []
        rtf, load = self.value(SIM_STATUS, 'real_time_factor'), self.value(SIM_STATUS, 'physics_load')
        if math.isfinite(rtf):
            parts.append(f'RTF {rtf:.2f} (load {100 * load:.0f} %)')
        speed, power = self.value(MONITOR_STATUS, 'speed'), self.value(MONITOR_STATUS, 'power_in')
        if math.isfinite(speed):
            parts.append(f'v {speed:.3f} m/s')
        if math.isfinite(power):
            parts.append(f'P_in {power:.2f} W')
        state = self.latest.get(SIM_STATUS, {}).get('state')
        if state:
            parts.append(state)
        return ', '.join(parts)


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


class Watcher:
    """An rclpy node in the starter: reads /diagnostics, calls the gait's ~/enable."""

    def __init__(self, domain_id: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from snake_description import interface
        self._rclpy = rclpy
        self.context = rclpy.Context()
        # Not rclpy's signal handler: the starter decides what stops (STOP).
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('stack_starter', context=self.context)
        self.view = StackView()
        self.node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
                                      self.view.on_diagnostics, 50)
        self.node.create_subscription(Clock, '/clock', self.view.on_clock, 10)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(remaining, 0.1))

    def call_set_bool(self, service: str, value: bool, timeout_s: float) -> str:
        from std_srvs.srv import SetBool
        client = self.node.create_client(SetBool, service)
        try:
            deadline = time.monotonic() + timeout_s
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise StartError(f'service {service} did not appear within {timeout_s:g} s')
                self.spin_for(0.1)
            future = client.call_async(SetBool.Request(data=value))
            while not future.done():
                if time.monotonic() > deadline:
                    raise StartError(f'service {service} did not answer within {timeout_s:g} s')
                self.spin_for(0.05)
            return future.result().message
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def wait_until_up(watcher: Watcher, children: list[Child], statuses, recorder: Child | None,
                  topics, timeout_s: float = STARTUP_TIMEOUT_S, states=None) -> None:
    """Wait for each status on /diagnostics, for ``states`` ({status: its ``state``
    value}) and, if recording, for the recorder's topics."""
    deadline = time.monotonic() + timeout_s
    while True:
        if STOP.signal_name:
            raise StartError(f'{STOP.signal_name} while starting')
        check_alive(children)
        missing = [s for s in statuses if s not in watcher.view.latest]
        missing += [f'{s} in state {state}' for s, state in (states or {}).items()
                    if watcher.view.latest.get(s, {}).get('state') != state]
        if recorder is not None:
            log = recorder.log_text()
            missing += [f'recorder on {t}' for t in topics if f'record: recording {t} ' not in log]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise StartError(f'not up after {timeout_s:g} s: {", ".join(missing)}')
        watcher.spin_for(0.2)
