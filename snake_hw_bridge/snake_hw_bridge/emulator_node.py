"""``ros2 run snake_hw_bridge module_emulator``: the nine modules' firmware on a CAN bus.

Answers the bridge like the real modules (:class:`snake_hw_bridge.core.emulator.EmulatorCore`),
logs every module state change as one line (``module 3 watchdog stop``,
``module 3 e-stop``, ``module 3 enabled``, ``module 3 fault OVERCURRENT``)
and publishes each module's state on ``/diagnostics`` as
``module_emulator: module <n>``. Faults are injected by parameter, also at run time.
``body_model`` chooses what the joints are: per-module servos (default) or the
joints of one simulated snake (``dynamics``, hardware-in-the-loop: a body plug-in
that snake_sim registers; the bridge package never imports the simulator). With
``publish_odom`` such a body's base_link pose goes to ``/odom``, as a lab's motion
capture would publish it on the robot, so the energy monitor measures speed and cost
of transport through the CAN bridge as it does on the simulator.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from snake_description import conversions as snake_conversions
from snake_description import interface
from snake_description.description import load_description
from snake_description.node_runner import run_node

from . import conversions, parameters
from .core import protocol as proto
from .core.canbus import BusOpenError
from .core.emulator import (
    DEFAULT_PHYSICS_RATE_HZ,
    PHYSICS_RATE_RANGE_HZ,
    EmulatorCore,
    FaultInjection,
    make_body,
)
from .parameters import ParameterSpec, node_ids
from .runtime import CoreNode

_FAULT_CODES = ', '.join(c.name for c in proto.FaultCode if c is not proto.FaultCode.NONE)
EMULATOR_PARAMETERS = [
    ParameterSpec('silent_modules', None, 'node ids that send nothing',
                  dynamic_typing=True),
    ParameterSpec('corrupt_modules', None,
                  'node ids whose FEEDBACK is corrupted (wrong length, out of range, unused id)',
                  dynamic_typing=True),
    ParameterSpec('delayed_modules', None,
                  'node ids whose FEEDBACK is sent reply_delay_s late', dynamic_typing=True),
    ParameterSpec('reply_delay_s', 0.05, 's, delay of the delayed modules', minimum=0.0,
                  maximum=10.0),
    ParameterSpec('faulted_modules', None,
                  'node ids that report fault_code and refuse to enable', dynamic_typing=True),
    ParameterSpec('fault_code', proto.FaultCode.OVERCURRENT.name, f'one of {_FAULT_CODES}'),
    ParameterSpec('watchdog_timeout_s', proto.FIRMWARE_WATCHDOG_TIMEOUT_S,
                  's without a host heartbeat before a module stops itself (the firmware\'s '
                  'is 0.1 s; lengthen only for a loaded test machine)', read_only=True,
                  minimum=0.01, maximum=10.0),
    ParameterSpec('load_damping', 0.05, 'N*m*s/rad, viscous load on each servo (servo body)',
                  read_only=True, minimum=0.0, maximum=100.0),
    ParameterSpec('servo_substep_s', 5e-4,
                  's, servo body: integration sub-step (backward Euler, stable at any step; '
                  'accuracy falls above ~1 ms); raise it only where the CPU is slow, e.g. an '
                  'emulated VM', read_only=True, minimum=1e-5, maximum=2e-2),
    ParameterSpec('body_model', 'servo',
                  'servo: each module a servo on a fixed load; or a body plug-in installed '
                  "(entry points 'snake_hw_bridge.emulator_bodies'): dynamics, the joints of "
                  'one simulated snake (from snake_sim, hardware-in-the-loop)', read_only=True),
    ParameterSpec('surface', '', "dynamics body: surface name from the description, '' = its "
                  'default', read_only=True),
    ParameterSpec('physics_rate_hz', DEFAULT_PHYSICS_RATE_HZ,
                  'Hz, dynamics body: fixed physics steps per second', read_only=True,
                  minimum=PHYSICS_RATE_RANGE_HZ[0], maximum=PHYSICS_RATE_RANGE_HZ[1]),
    ParameterSpec('publish_odom', False,
                  'a body that moves the robot (dynamics): publish its base_link pose and '
                  'velocity on /odom (nav_msgs/Odometry, REP-105), what a lab\'s motion '
                  'capture would give; refused with the servo body', read_only=True),
    ParameterSpec('odom_rate_hz', 50.0, 'Hz (node clock), /odom rate with publish_odom',
                  read_only=True, minimum=1.0, maximum=1000.0),
    ParameterSpec('diagnostics_period_s', 0.5, 's between /diagnostics messages',
                  read_only=True, minimum=0.05, maximum=60.0),
    # The firmware's figures; a slow test machine (the vcan VM's emulated CPU) lengthens
    # them to leave CPU to the bridge, with the bridge's timeouts to match.
    ParameterSpec('tick_period_s', proto.EMULATOR_TICK_PERIOD_S,
                  's between the firmware ticks that check the watchdog and send STATUS '
                  '(lengthen only for a slow test machine)', read_only=True,
                  minimum=1e-3, maximum=1.0),
    ParameterSpec('status_period_s', proto.STATUS_PERIOD_S,
                  "s between a module's STATUS frames (lengthen only for a slow test machine)",
                  read_only=True, minimum=1e-3, maximum=10.0),
]


def faults_from(values: dict) -> FaultInjection:
    def ids(name):
        return node_ids(name, values[name])
    try:
        code = proto.FaultCode[str(values['fault_code']).upper()]
    except KeyError:
        raise ValueError(f'fault_code must be one of {_FAULT_CODES}, '
                         f'got {values["fault_code"]!r}') from None
    return FaultInjection(silent=ids('silent_modules'), corrupt=ids('corrupt_modules'),
                          delayed=ids('delayed_modules'), reply_delay_s=values['reply_delay_s'],
                          faulted=ids('faulted_modules'), fault_code=code)


class EmulatorNode(CoreNode):

    def __init__(self, **kwargs):
        super().__init__('module_emulator', **kwargs)
        self.description = load_description()
        specs, values, self.config = parameters.declare_with_bus(
            self, self.description, 'vcan0', EMULATOR_PARAMETERS)
        faults = faults_from(values)
        body = make_body(values['body_model'], self.description, surface=values['surface'],
                         load_damping=values['load_damping'],
                         servo_substep_s=values['servo_substep_s'],
                         physics_rate_hz=values['physics_rate_hz'])
        if values['publish_odom'] and body.base_motion() is None:    # before the bus opens
            raise ValueError(f'publish_odom: the {values["body_model"]} body does not move '
                             f'the robot (body_model dynamics does)')
        self.core = EmulatorCore.open(self.config, self.description, faults, body=body,
                                      watchdog_timeout_s=values['watchdog_timeout_s'],
                                      status_period_s=values['status_period_s'])
        parameters.on_change(self, specs, lambda v: faults_from(v).check(self.core.node_ids),
                             self._apply_parameters)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        self.create_timer(values['tick_period_s'], self._on_tick)
        if values['publish_odom']:
            self._odom_pub = self.create_publisher(Odometry, interface.ODOM_TOPIC, 10)
            self.create_timer(1.0 / values['odom_rate_hz'], self._publish_odom)
        self.create_timer(values['diagnostics_period_s'], self._publish_diagnostics)
        self.get_logger().info(
            f'module_emulator: {len(self.core.node_ids)} modules (nodes '
            f'{list(self.core.node_ids)}) on {self.config.interface} {self.config.channel}; '
            f'faults: {self._describe(faults)}')
        self.get_logger().info(f'body model {body.summary}')

    @staticmethod
    def _describe(faults: FaultInjection) -> str:
        parts = [f'{name}={sorted(getattr(faults, name))}'
                 for name in ('silent', 'corrupt', 'delayed', 'faulted') if getattr(faults, name)]
        return ', '.join(parts) or 'none'

    def _apply_parameters(self, values, changes) -> None:
        faults = faults_from(values)
        self.core.set_faults(faults)
        self.get_logger().info(f'faults now: {self._describe(faults)}')

    def _on_tick(self) -> None:
        self.core.tick()
        self.log_core_events()

    def _publish_odom(self) -> None:
        pose, velocity = self.core.base_motion()
        self._odom_pub.publish(snake_conversions.planar_odometry(
            pose, velocity, self.get_clock().now().to_msg()))

    def _publish_diagnostics(self) -> None:
        self._diagnostics_pub.publish(conversions.diagnostics_msg(
            self.core.diagnostics(), self.get_name(), self.now_s()))


def main(args=None) -> int:
    return run_node(EmulatorNode, program='module_emulator', args=args,
                    start_failures=(BusOpenError,))


if __name__ == '__main__':
    raise SystemExit(main())
