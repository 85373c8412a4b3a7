"""``ros2 run snake_hw_bridge bridge_node``: joint trajectories to the modules over CAN.

Same ROS interface as snake_sim's sim_node (``snake_description.interface``):
subscribes the joint trajectory, publishes ``/joint_states`` (with effort) and
``/diagnostics``, serves ``~/emergency_stop`` (Trigger) and ``~/enable``
(SetBool). All logic is in :class:`snake_hw_bridge.core.bridge.BridgeCore`;
this node translates parameters, messages and services, and runs the control
timer. Parameters: see ``BRIDGE_PARAMETERS`` and docs/hardware_bridge.md.
"""
from __future__ import annotations

import dataclasses
import functools
import math

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description
from snake_description.node_runner import run_node

from . import conversions, parameters
from .core import protocol as proto
from .core.bridge import BridgeCore, BridgeSettings
from .core.canbus import BusOpenError
from .parameters import ParameterSpec
from .runtime import CoreNode

BRIDGE_PARAMETERS = [
    ParameterSpec('control_rate_hz', proto.DEFAULT_CONTROL_RATE_HZ,
                  'Hz, setpoint + SYNC cycles per second', minimum=1.0, maximum=1000.0),
    ParameterSpec('command_timeout_s', proto.DEFAULT_COMMAND_TIMEOUT_S,
                  's without a trajectory before holding the pose', minimum=0.01, maximum=60.0),
    ParameterSpec('disable_timeout_s', proto.DEFAULT_DISABLE_TIMEOUT_S,
                  's without a trajectory before disabling the modules', minimum=0.02,
                  maximum=600.0),
    ParameterSpec('feedback_timeout_cycles', proto.DEFAULT_FEEDBACK_TIMEOUT_CYCLES,
                  'control cycles without FEEDBACK before a module is stale', minimum=1,
                  maximum=1000),
    ParameterSpec('status_timeout_s', proto.DEFAULT_STATUS_TIMEOUT_S,
                  's without STATUS before the head module is stale', minimum=0.05,
                  maximum=60.0),
    ParameterSpec('auto_enable', True, 'the first valid trajectory enables the modules'),
    ParameterSpec('rx_queue_size', 1024, 'frames buffered between CAN reader and control loop',
                  read_only=True, minimum=1, maximum=1_000_000),
    ParameterSpec('diagnostics_period_s', 0.5, 's between /diagnostics messages',
                  read_only=True, minimum=0.05, maximum=60.0),
]
_SETTINGS_FIELDS = {f.name for f in dataclasses.fields(BridgeSettings)}


def settings_from(values: dict) -> BridgeSettings:
    return BridgeSettings(**{k: v for k, v in values.items() if k in _SETTINGS_FIELDS})


class BridgeNode(CoreNode):

    def __init__(self, **kwargs):
        super().__init__('bridge_node', **kwargs)
        self.description = load_description()
        specs, values, self.config = parameters.declare_with_bus(
            self, self.description, 'can0', BRIDGE_PARAMETERS)
        self.core = BridgeCore.open(self.config, self.description, settings_from(values),
                                    clock=self.now_s)
        parameters.on_change(self, specs, settings_from, self._apply_parameters)

        self._joint_states_pub = self.create_publisher(
            JointState, interface.JOINT_STATES_TOPIC, qos_profile_sensor_data)
        self._joint_state_s = -math.inf     # stamp of the last joint state published
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        # Raw: the bytes are taken as they are; the point count is checked before anything
        # is converted, and the conversion runs on the core's intake thread.
        self.create_subscription(JointTrajectory, interface.TRAJECTORY_TOPIC,
                                 self._on_trajectory,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
        self.create_service(Trigger, interface.EMERGENCY_STOP_SERVICE, self._on_emergency_stop)
        self.create_service(SetBool, interface.ENABLE_SERVICE, self._on_enable)
        self._control_timer = self.create_timer(self.core.settings.period_s, self._on_control)
        self.create_timer(values['diagnostics_period_s'], self._publish_diagnostics)
        self.get_logger().info(
            f'bridge_node: {self.config.interface} {self.config.channel} '
            f'{self.config.bitrate} bit/s, {len(self.core.modules)} modules '
            f'(nodes {list(self.core.protocol.node_ids)}), '
            f'{self.core.settings.control_rate_hz:g} Hz')

    def _apply_parameters(self, values, changes) -> None:
        previous = self.core.settings
        self.core.settings = settings_from(values)
        if self.core.settings.control_rate_hz != previous.control_rate_hz:
            self._control_timer.cancel()
            self._control_timer = self.create_timer(self.core.settings.period_s, self._on_control)
        self.get_logger().info(f'parameters changed: {sorted(p.name for p in changes)}')

    def _on_trajectory(self, data: bytes) -> None:
        now = self.now_s()
        try:
            points = conversions.trajectory_point_count(data)
        except ValueError as exc:
            points = 0        # let the conversion reject it, with its reason
            self.get_logger().debug(f'trajectory size unreadable: {exc}')
        self.core.receive_trajectory(points, functools.partial(
            conversions.trajectory_fields_from_cdr, data), now)
        self._log_rejections()
        self.log_core_events()

    def _log_rejections(self) -> None:
        for reason in self.core.take_rejections():
            self.get_logger().warning(f'trajectory rejected, nothing sent: {reason}',
                                      throttle_duration_sec=1.0)

    def _on_control(self) -> None:
        now = self.now_s()
        if self.core.step(now):
            # One message per SYNC answered, stamped with it (when the modules sampled).
            for sample in self.core.joint_states_since(self._joint_state_s):
                self._joint_state_s = sample.stamp_s
                self._joint_states_pub.publish(conversions.joint_state_msg(
                    sample, self.core.joint_names, sample.stamp_s))
        self._log_rejections()     # those prepared on the intake thread
        self.log_core_events()

    def _on_emergency_stop(self, request, response):
        response.message = self.core.emergency_stop(self.now_s())
        response.success = True
        self.log_core_events()
        return response

    def _on_enable(self, request, response):
        response.success, response.message = self.core.enable(request.data, self.now_s())
        self.get_logger().info(f'~/enable({request.data}): {response.message}')
        self.log_core_events()
        return response

    def _publish_diagnostics(self) -> None:
        now = self.now_s()
        self._diagnostics_pub.publish(conversions.diagnostics_msg(
            self.core.diagnostics(now), self.get_name(), now))


def main(args=None) -> int:
    return run_node(BridgeNode, program='bridge_node', args=args, start_failures=(BusOpenError,))


if __name__ == '__main__':
    raise SystemExit(main())
