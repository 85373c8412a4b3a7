"""``ros2 run snake_sim terrain_estimator``: the ground's friction, felt by the joints.

Subscribes ``/joint_states`` (position rad, velocity rad/s, effort N*m; sim or robot
alike) and, every ``period_s`` seconds of message stamps, fits the ground to the last
``window_s`` seconds, on a worker thread (the subscription keeps taking messages
meanwhile): with ``friction:=viscous`` (default) C_T and C_N (1/s,
:func:`snake_sim.core.terrain.estimate_viscous_friction`), with ``friction:=coulomb``
mu_T and mu_N (:func:`~snake_sim.core.terrain.estimate_coulomb_friction`; a fit runs
at 0.4-0.85x the data rate on one core, ``benchmarks/bench_terrain.py --friction
coulomb``, so estimates come as fast as they are computed, later than every period).
Publishes:

  ``/odom/model`` nav_msgs/Odometry (``odom`` -> ``base_link``, REP-105), after each
      estimate: the base motion the model predicts from the window's joints on the
      ground just estimated (:func:`snake_sim.core.terrain.model_odometry`), joined to
      what was published before (:class:`~snake_sim.core.terrain.OdometryChain`), at
      ``model_odom_rate_hz`` of stamps: one estimate period late, for a robot without
      motion capture (the energy monitor uses it when no /odom comes); nothing after
      a poor fit;
  ``~/friction`` std_msgs/Float64MultiArray, after each estimate:
      [c_t 1/s, c_n 1/s, c_t_relative_std, c_n_relative_std, r_squared]
      (layout.dim[0].label 'c_t,c_n,c_t_relative_std,c_n_relative_std,r_squared',
      ``interface.TERRAIN_FRICTION_LAYOUT``; with friction:=coulomb mu_t, mu_n, ...:
      ``interface.TERRAIN_COULOMB_LAYOUT``); gait_node's efficient mode follows the
      viscous one;
  ``/diagnostics`` one status 'snake_sim: terrain_estimator' at ``publish_rate_hz``
      (wall): OK with the estimate; WARN 'poor fit' (R^2 below 0.9 or no convergence),
      'stale' (no joint state for ``stale_after_s`` wall seconds; the last estimate is
      kept), or 'no estimate' with the reason. Keys: state, reason, friction, c_t, c_n
      (mu_t, mu_n), ratio, c_t_relative_std, c_n_relative_std (mu_...), r_squared,
      rms_residual_nm, samples, estimates, window_span_s, refused_samples,
      window_restarts.

Joint states with non-finite values are left out of the window (counted); a stamp
that goes back restarts it.
"""
from __future__ import annotations

import concurrent.futures
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from snake_description import conversions, interface
from snake_description.description import load_description
from snake_description.node_runner import run_node
from snake_description.parameter_checks import positive_parameter

from .core.friction import FRICTION_KINDS
from .core.model import SnakeModel
from .core.terrain import (
    FrictionEstimate,
    JointStateWindow,
    OdometryChain,
    estimate_coulomb_friction,
    estimate_status,
    estimate_viscous_friction,
    estimated_ground,
    model_odometry,
)

DIAGNOSTIC_NAME = 'snake_sim: terrain_estimator'
FEEDBACK_DEPTH = 200

_PARAMETERS = {
    'window_s': (8.0, 's of joint-state stamps one estimate fits (a few gait periods)'),
    'period_s': (2.0, 's of joint-state stamps between estimates'),
    'burn_in_s': (1.0, 's at the window start left out of the fit (the model base settles)'),
    'publish_rate_hz': (1.0, 'Hz (wall), /diagnostics rate'),
    'stale_after_s': (2.0, 's (wall) without a joint state before the estimate is stale'),
    'model_odom_rate_hz': (20.0, 'Hz of stamps, /odom/model samples (after each estimate)'),
    'surface': ('', "surface whose C_T, C_N (mu_T, mu_N) start the search, '' = the default"),
    'friction': ('viscous', 'the ground model fitted: viscous (C_T, C_N) or coulomb (mu_T, mu_N)'),
}
ESTIMATORS = {'viscous': estimate_viscous_friction, 'coulomb': estimate_coulomb_friction}
LAYOUTS = {'viscous': interface.TERRAIN_FRICTION_LAYOUT, 'coulomb': interface.TERRAIN_COULOMB_LAYOUT}


class TerrainEstimatorNode(Node):

    def __init__(self, **kwargs):
        super().__init__('terrain_estimator', **kwargs)
        for name, (default, text) in _PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True, dynamic_typing=isinstance(default, float)))
        values = {name: self.get_parameter(name).value for name in _PARAMETERS}
        for name, (default, _) in _PARAMETERS.items():
            if isinstance(default, float):
                values[name] = positive_parameter(name, values[name])
        self._kind = values['friction']
        if self._kind not in FRICTION_KINDS:
            raise ValueError(f'friction must be one of {FRICTION_KINDS}, got {self._kind!r}')
        robot = load_description()
        start = robot.surface(values['surface'] or None)    # DescriptionError: exit 2
        self._initial = (start.c_t, start.c_n) if self._kind == 'viscous' else (start.mu_t,
                                                                                start.mu_n)
        self._model = SnakeModel.from_description(robot)
        self._joint_names = list(robot.joint_names)
        self._burn_in_s = values['burn_in_s']
        if self._burn_in_s >= values['window_s']:
            raise ValueError(f'burn_in_s ({self._burn_in_s:g} s) must be shorter than '
                             f'window_s ({values["window_s"]:g} s)')
        self._stale_after_s = values['stale_after_s']
        self.window = JointStateWindow(values['window_s'], values['period_s'])
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1)
        self._pending: concurrent.futures.Future | None = None
        self.estimate: FrictionEstimate | None = None
        self._error: str | None = None
        self._estimates = 0
        self._heard_wall: float | None = None
        self._epoch_ns: int | None = None

        self._odometry = OdometryChain(1.0 / values['model_odom_rate_hz'], self._burn_in_s)
        # ~/friction under the node name: interface.TERRAIN_FRICTION_TOPIC
        self._array_pub = self.create_publisher(Float64MultiArray, '~/friction', 10)
        # A window's samples go out at once: deep enough for a period's worth.
        self._odom_pub = self.create_publisher(Odometry, interface.MODEL_ODOM_TOPIC, QoSProfile(
            depth=max(10, int(2 * values['period_s'] * values['model_odom_rate_hz']))))
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        feedback = QoSProfile(depth=FEEDBACK_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(JointState, interface.JOINT_STATES_TOPIC, self._on_joint_state,
                                 feedback)
        self.create_timer(0.1, self._collect)
        self.create_timer(1.0 / values['publish_rate_hz'], self._publish_diagnostics)
        self.get_logger().info(
            f'terrain_estimator: window {self.window.window_s:g} s every '
            f'{self.window.period_s:g} s, {self._kind} friction, search from '
            f'{self._initial[0]:g}, {self._initial[1]:g} ({start.name})')

    def _on_joint_state(self, msg: JointState) -> None:
        sample = conversions.joint_state_arrays(msg, self._joint_names)
        if sample is None:
            self.get_logger().warn(f'joint state without all of {self._joint_names} or '
                                   'without efforts: ignored', throttle_duration_sec=5.0)
            return
        self._heard_wall = time.monotonic()
        ns = Time.from_msg(msg.header.stamp).nanoseconds or self.get_clock().now().nanoseconds
        if self._epoch_ns is None:
            self._epoch_ns = ns
        self.window.push((ns - self._epoch_ns) * 1e-9, *sample)
        if self._pending is None and self.window.due():
            t, q, dq, tau = self.window.take()
            self._pending = self._worker.submit(
                self._estimate_and_locate, t, q, dq, tau, self._initial)

    def _estimate_and_locate(self, t, q, dq, tau, initial):
        """(estimate, odometry samples): the worker's job, no ROS call."""
        estimate = ESTIMATORS[self._kind](self._model, t, q, dq, tau, initial=initial,
                                          burn_in_s=self._burn_in_s)
        if estimate_status(estimate, None)[0] != 'ok':
            return estimate, ()          # a poor fit's ground would send the odometry astray
        return estimate, self._odometry.extend(model_odometry(
            self._model, estimated_ground(estimate), t, q, dq))

    def _collect(self) -> None:
        """Take a finished estimate (the worker makes no ROS call)."""
        if self._pending is None or not self._pending.done():
            return
        future, self._pending = self._pending, None
        try:
            estimate, located = future.result()
        except ValueError as error:          # a window that cannot be fitted: say why
            self._error = str(error)
            return
        for t, x, y, yaw, vx, vy, rate in located:
            self._odom_pub.publish(conversions.planar_odometry(
                (x, y, yaw), (vx, vy, rate), Time(nanoseconds=self._epoch_ns + int(round(
                    t * 1e9))).to_msg()))
        self._error = None
        self.estimate = estimate
        self._estimates += 1
        self._initial = (estimate.c_t, estimate.c_n)     # the ground changes slowly
        self._array_pub.publish(Float64MultiArray(
            layout=_layout(LAYOUTS[self._kind]),
            data=[estimate.c_t, estimate.c_n, estimate.c_t_relative_std,
                  estimate.c_n_relative_std, estimate.r_squared]))

    def _publish_diagnostics(self) -> None:
        state, reason = estimate_status(self.estimate, self._error)
        silent = self._heard_wall is None or time.monotonic() - self._heard_wall > self._stale_after_s
        if silent and self.estimate is not None:
            state, reason = 'stale', (f'no joint state for more than {self._stale_after_s:g} s; '
                                      f'the last estimate is kept')
        level = DiagnosticStatus.OK if state == 'ok' else DiagnosticStatus.WARN
        e = self.estimate
        tangential, normal, tangential_std, normal_std, _ = LAYOUTS[self._kind]
        values = {'state': state, 'reason': reason, 'friction': self._kind,
                  tangential: e.c_t if e else math.nan, normal: e.c_n if e else math.nan,
                  'ratio': e.ratio if e else math.nan,
                  tangential_std: e.c_t_relative_std if e else math.nan,
                  normal_std: e.c_n_relative_std if e else math.nan,
                  'r_squared': e.r_squared if e else math.nan,
                  'rms_residual_nm': e.rms_residual if e else math.nan,
                  'samples': e.samples if e else 0, 'estimates': self._estimates,
                  'window_span_s': self.window.span_s, 'refused_samples': self.window.refused,
                  'window_restarts': self.window.restarts}
        self._diagnostics_pub.publish(conversions.status_to_diagnostics(
            DIAGNOSTIC_NAME, 'terrain', level, f'{state}: {reason}', values,
            self.get_clock().now().to_msg()))

    def destroy_node(self):
        self._worker.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()


def _layout(columns):
    layout = Float64MultiArray().layout
    layout.dim = [MultiArrayDimension(label=','.join(columns), size=len(columns),
                                      stride=len(columns))]
    return layout


def main(args=None) -> int:
    return run_node(TerrainEstimatorNode, program='terrain_estimator', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
