"""``ros2 run snake_energy energy_monitor``: live mechanical energy figures of the snake.

(``ros2 run snake_gait energy_monitor`` is the same program: it moved here.)

Subscribes ``/joint_states`` (sensor_msgs/JointState: effort = joint torque)
and the gait's ``/joint_trajectory_controller/joint_trajectory`` (the reference
for the tracking error, :mod:`snake_energy.core.tracking`) and, when something
publishes it, ``/odom`` (nav_msgs/Odometry, REP-105: the pose of
``base_link``, from which and the joint angles the COM and body heading follow), or,
while no ``/odom`` comes (a robot without motion capture), the terrain estimator's
model odometry ``/odom/model`` (the figures' window then ends where its poses do, a
period behind; ``speed_source`` in /diagnostics says which); the same code runs
against the simulator and the hardware bridge. The figures are
:class:`snake_energy.core.energy.RollingEnergyMonitor`'s over the last
``window_s`` seconds of message stamps, averaged over whole gait periods
(period from ``period_s``, else detected from the joint angles).

Publishes, at ``publish_rate_hz`` (wall):
  ``~/<figure>`` std_msgs/Float64, one topic per figure in :data:`FIGURE_TOPICS`
      (power_in W, power_in_peak W, work_positive J, work_negative J, speed m/s,
      heading_rate rad/s, cost_of_transport, tow_efficiency, period_s s, arc_speed
      m/s, turning_radius m; definitions in snake_energy.core.figures), plus
      ``~/energy_total`` J, the input work since the monitor started;
  ``~/power_per_joint`` std_msgs/Float64MultiArray, W, tail to head;
  ``/diagnostics`` one status 'snake_gait: energy_monitor' with every figure
      (``window_start_s`` counted from the first message stamp, and
      ``window_start_stamp_s`` on the stamps' own clock, as other nodes' stamps);
and on every joint state ``~/power_instant`` std_msgs/Float64, W, sum tau_i dphi_i.
NaN means "not available" (no odometry, no period yet, no c_t).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from snake_description import conversions, interface
from snake_description.description import load_description
from snake_description.node_runner import run_node

from .core.energy import EnergyFigures, RollingEnergyMonitor
from .core.monitor_settings import DESCRIPTIONS, LIVE_PARAMETERS, MonitorSettings
from .core.tracking import TrackingWindow, tracking_percent

DIAGNOSTIC_NAME = 'snake_gait: energy_monitor'
FEEDBACK_DEPTH = 200
# s (wall) without /odom after which the model odometry stands in for it
MEASURED_ODOM_STALE_S = 2.0
# EnergyFigures fields published as one Float64 topic each (~/<name>); the
# other names of interface.ENERGY_FIGURE_NAMES have publishers of their own.
_OWN_PUBLISHERS = ('energy_total', 'power_instant', 'power_per_joint')
FIGURE_TOPICS = tuple(name for name in interface.ENERGY_FIGURE_NAMES
                      if name not in _OWN_PUBLISHERS)


class EnergyMonitorNode(Node):

    def __init__(self, **kwargs):
        super().__init__('energy_monitor', **kwargs)
        for name, default in dataclasses.asdict(MonitorSettings()).items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=DESCRIPTIONS[name], read_only=name not in LIVE_PARAMETERS,
                dynamic_typing=isinstance(default, float)))
        self.settings = MonitorSettings.from_mapping(self._parameter_values())
        robot = load_description()
        self._joint_names = list(robot.joint_names)
        self.monitor = self.settings.monitor(robot)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._epoch_ns: int | None = None   # first stamp: times are kept relative to it
        self._pose_source = 'none'          # the topic the buffered poses came from
        self._measured_odom_wall = -math.inf
        self._skipped = 0                   # joint states without our joints

        self._figure_pubs = {name: self.create_publisher(Float64, f'~/{name}', 10)
                             for name in FIGURE_TOPICS}
        self._energy_pub = self.create_publisher(Float64, '~/energy_total', 10)
        self._instant_pub = self.create_publisher(Float64, '~/power_instant', 10)
        self._per_joint_pub = self.create_publisher(Float64MultiArray, '~/power_per_joint', 10)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        # Best effort takes reliable and best-effort publishers alike; deep, so
        # a second of 100 Hz feedback survives a busy moment of this process.
        feedback = QoSProfile(depth=FEEDBACK_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(JointState, interface.JOINT_STATES_TOPIC, self._on_joint_state,
                                 feedback)
        self.create_subscription(Odometry, interface.ODOM_TOPIC, self._on_odom, feedback)
        self.create_subscription(Odometry, interface.MODEL_ODOM_TOPIC, self._on_model_odom,
                                 feedback)
        # The gait's reference, for the tracking error: reliable as the gait publishes it
        # (a lost message would leave a gap in the reference).
        self.tracking = TrackingWindow(self.monitor.window_s)
        self.create_subscription(JointTrajectory, interface.TRAJECTORY_TOPIC,
                                 self._on_trajectory, QoSProfile(
                                     depth=FEEDBACK_DEPTH,
                                     reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(1.0 / self.settings.publish_rate_hz, self._publish_figures)
        self.get_logger().info(
            f'energy_monitor: window {self.monitor.window_s:g} s, period '
            f'{"detected" if self.monitor.period_s is None else f"{self.monitor.period_s:g} s"}, '
            f'mass {self.monitor.total_mass:g} kg, C_T {self.monitor.c_t:g} 1/s')

    def _parameter_values(self, changes=()) -> dict:
        """Every parameter's current value, with ``changes`` (rclpy Parameters) applied."""
        values = {name: self.get_parameter(name).value for name in DESCRIPTIONS}
        return values | {p.name: p.value for p in changes}

    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            MonitorSettings.from_mapping(self._parameter_values(parameters))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        self.settings = MonitorSettings.from_mapping(self._parameter_values(parameters))
        self.monitor.period_s = self.settings.period_s or None

    def _seconds(self, stamp) -> float:
        """s since the first stamp seen (node clock for zero stamps)."""
        ns = Time.from_msg(stamp).nanoseconds or self.get_clock().now().nanoseconds
        if self._epoch_ns is None or ns < self._epoch_ns:
            self._epoch_ns = ns
        return (ns - self._epoch_ns) * 1e-9

    def _on_joint_state(self, msg: JointState) -> None:
        sample = conversions.joint_state_arrays(msg, self._joint_names)
        if sample is None:
            self._skipped += 1
            self.get_logger().warn(f'joint state without all of {self._joint_names} or '
                                   'without efforts: ignored', throttle_duration_sec=5.0)
            return
        t = self._seconds(msg.header.stamp)
        self.monitor.push_joint_state(t, *sample)
        self.tracking.push_joint_state(t, sample[0])
        self._instant_pub.publish(Float64(data=self.monitor.latest_power))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        """Keep the reference on the joint states' time axis (s since their first stamp)."""
        if self._epoch_ns is None:
            return                       # no joint state yet: nothing to compare with
        order = [list(msg.joint_names).index(name) for name in self._joint_names
                 if name in msg.joint_names]
        if len(order) != len(self._joint_names) or not msg.points:
            return
        times, positions, velocities = conversions.trajectory_to_arrays(msg)
        ns = Time.from_msg(msg.header.stamp).nanoseconds or self.get_clock().now().nanoseconds
        self.tracking.push_reference((ns - self._epoch_ns) * 1e-9, times, positions[:, order],
                                     velocities[:, order])

    def _on_odom(self, msg: Odometry) -> None:
        self._measured_odom_wall = time.monotonic()
        self._push_pose(interface.ODOM_TOPIC, msg)

    def _on_model_odom(self, msg: Odometry) -> None:
        if time.monotonic() - self._measured_odom_wall > MEASURED_ODOM_STALE_S:
            self._push_pose(interface.MODEL_ODOM_TOPIC, msg)

    def _push_pose(self, source: str, msg: Odometry) -> None:
        if source != self._pose_source:
            self.monitor.clear_odometry()      # another frame: never mix the two
            self._pose_source = source
        x, y, heading = conversions.odometry_planar_pose(msg)
        self.monitor.push_odom(self._seconds(msg.header.stamp), x, y, heading)

    def _publish_figures(self) -> None:
        figures = self._with_tracking(self.monitor.figures())
        for name, publisher in self._figure_pubs.items():
            publisher.publish(Float64(data=float(getattr(figures, name))))
        self._energy_pub.publish(Float64(data=self.monitor.work_total))
        self._per_joint_pub.publish(Float64MultiArray(data=list(figures.power_per_joint)))
        self._diagnostics_pub.publish(conversions.status_to_diagnostics(
            DIAGNOSTIC_NAME, 'energy', _level(figures), _summary(figures),
            _diagnostic_values(figures, self.monitor, self._epoch_ns) | {
                'speed_source': self._pose_source if math.isfinite(figures.speed) else 'none'},
            self.get_clock().now().to_msg()))


    def _with_tracking(self, figures: EnergyFigures) -> EnergyFigures:
        """The figures with the tracking error over their window (NaN without a reference)."""
        if not figures.duration_s > 0:
            return figures
        rms, amplitude = self.tracking.error(figures.window_start_s, figures.window_end_s)
        return dataclasses.replace(figures, tracking_error_rms=rms,
                                   tracking_error_percent=tracking_percent(rms, amplitude))


def _diagnostic_values(figures: EnergyFigures, monitor: RollingEnergyMonitor,
                       epoch_ns: int | None) -> dict:
    values = figures.as_dict()
    # window_start_s counts from the first message stamp; this one is on the stamps'
    # own clock (s since its epoch: the wall clock's, or /clock's), as other nodes'
    # header stamps are.
    values['window_start_stamp_s'] = (epoch_ns * 1e-9 + figures.window_start_s
                                      if epoch_ns is not None else math.nan)
    per_joint = values.pop('power_per_joint')
    values.update({f'power_joint_{k + 1}': p for k, p in enumerate(per_joint)})
    values.update(energy_total=monitor.work_total, samples=monitor.samples_total,
                  restarts=monitor.restarts)
    return values


def _level(figures: EnergyFigures) -> bytes:
    return DiagnosticStatus.OK if figures.periods_averaged > 0 else DiagnosticStatus.WARN


def _summary(figures: EnergyFigures) -> str:
    if figures.duration_s <= 0:
        return 'waiting for joint states'
    text = f'P_in {figures.power_in:.3f} W over {figures.duration_s:.1f} s'
    if figures.periods_averaged == 0:
        text += ' (no whole gait period yet)'
    if math.isfinite(figures.speed):
        text += f', speed {figures.speed:.3f} m/s'
    return text


def main(args=None):
    return run_node(EnergyMonitorNode, program='energy_monitor', args=args)


if __name__ == '__main__':
    sys.exit(main())
