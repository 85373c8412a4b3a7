"""``ros2 run snake_gait gait_node``: serpenoid joint trajectories for the snake.

Publishes ``trajectory_msgs/JointTrajectory`` on
``/joint_trajectory_controller/joint_trajectory`` at ``rate_hz``, each message
holding ``horizon_points`` points over ``horizon_s`` seconds from its stamp.
Parameters are checked by :class:`snake_gait.core.settings.GaitSettings`;
which gait to head for (parameters, /cmd_vel, efficient mode, staleness) is
:class:`snake_gait.core.commander.GaitCommander`; the gait itself is
:class:`snake_gait.core.GaitGenerator`. This node only translates parameters,
services, messages and log lines.

Services: ``~/enable`` (std_srvs/SetBool) starts or stops with ramps.
Subscribes ``/cmd_vel`` (geometry_msgs/Twist): linear.x m/s and angular.z
rad/s choose omega and gamma while fresh; a stale command stops the wave.
Publishes its state on ``/diagnostics`` at 1 Hz.

``gait_mode:=efficient``: the energy study's gait map
(:mod:`snake_gait.core.gait_map`) chooses alpha, beta and omega for a target
speed on ``surface`` (its C_T/C_N): /cmd_vel linear.x while fresh, else the
``target_speed`` parameter; angular.z still chooses gamma. With ``follow_terrain``
(default true) it subscribes the terrain estimator's ``/terrain_estimator/friction``
(std_msgs/Float64MultiArray, columns ``interface.TERRAIN_FRICTION_LAYOUT``) and
chooses for the estimated C_T/C_N while good estimates come (``ground_ratio`` and
``ground_source`` in /diagnostics say which).
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description
from snake_description.node_runner import run_node

from . import conversions
from .core import PAPER_EFFICIENT_GAIT, GaitGenerator, SerpenoidParams
from .core.commander import Decision, GaitCommander
from .core.settings import GaitSettings

DIAGNOSTICS_PERIOD_S = 1.0
DIAGNOSTIC_NAME = 'snake_gait: gait_node'


def _default_parameters(desc) -> dict:
    gait = PAPER_EFFICIENT_GAIT
    n = desc.n_links
    return {
        'shape_mode': 'alpha_beta_gamma',
        'alpha': gait.alpha, 'beta': gait.beta, 'gamma': gait.gamma, 'omega': gait.omega,
        # Eq. 2 equivalents of the default shape, so switching shape_mode to
        # 'abc' without setting a, b, c keeps the same gait.
        'a': gait.alpha / abs(math.sin(gait.beta / 2.0)), 'b': gait.beta * n, 'c': -gait.gamma * n,
        'rate_hz': 50.0, 'horizon_s': 0.2, 'horizon_points': 11,
        'ramp_time_s': desc.gait.ramp_time, 'amplitude_rate': desc.gait.amplitude_rate,
        'omega_rate': 2.0, 'cmd_vel_timeout_s': 0.5, 'autostart': True,
        'gait_mode': 'manual', 'target_speed': 0.0, 'surface': desc.default_surface,
        'follow_terrain': True, 'terrain_timeout_s': 30.0, 'terrain_hysteresis': 0.25,
    }


_DESCRIPTIONS = {
    'shape_mode': 'alpha_beta_gamma (use alpha, beta, gamma) or abc (Eq. 2 from a, b, c)',
    'alpha': 'rad, half the joint amplitude: joints swing +/- 2*alpha (Eq. 1)',
    'beta': 'rad, phase lag between adjacent joints (Eq. 1)',
    'gamma': 'rad, joint offset; nonzero turns on a circle (Eq. 1)',
    'omega': 'rad/s, wave frequency; > 0 with beta > 0 crawls toward the head',
    'a': 'rad, Eq. 2 amplitude total (shape_mode abc)',
    'b': 'rad, Eq. 2 phase total over the body (shape_mode abc)',
    'c': 'rad, Eq. 2 offset total (shape_mode abc)',
    'rate_hz': 'Hz, trajectory messages per second',
    'horizon_s': 's, time covered by the points of one message',
    'horizon_points': 'points per trajectory message',
    'ramp_time_s': 's, start-from-straight and stop-to-straight envelope',
    'amplitude_rate': 'rad/s, slew limit of alpha, beta and gamma',
    'omega_rate': 'rad/s^2, slew limit of omega',
    'cmd_vel_timeout_s': 's, a /cmd_vel older than this stops the wave',
    'autostart': 'start the gait (with its ramp) when the node starts',
    'gait_mode': 'manual (alpha, beta, omega parameters) or efficient (gait map picks them)',
    'target_speed': 'm/s, efficient mode: forward speed when no fresh /cmd_vel',
    'surface': 'efficient mode: surface name from the description (its C_T/C_N)',
    'follow_terrain': 'efficient mode: use the terrain estimator\'s C_T/C_N while fresh and good',
    'terrain_timeout_s': 's, a ground estimate older than this stops counting',
    'terrain_hysteresis': 'relative change of the estimated C_T/C_N that re-targets the gait',
}


class GaitNode(Node):

    def __init__(self, **kwargs):
        super().__init__('gait_node', **kwargs)
        self._desc = load_description()
        self._joint_names = list(self._desc.joint_names)
        defaults = _default_parameters(self._desc)
        for name, value in defaults.items():
            self.declare_parameter(name, value,
                                   ParameterDescriptor(description=_DESCRIPTIONS[name]))
        self._check_args = dict(n_links=self._desc.n_links,
                                position_limit=self._desc.limits.position,
                                max_omega=self._desc.gait.max_omega)
        self.settings = GaitSettings.from_mapping(self._parameter_values(), **self._check_args)
        self.commander = GaitCommander(self._desc, self.settings)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.generator = GaitGenerator(
            self._desc.n_joints, self.settings.serpenoid(self._desc.n_links),
            position_limit=self._desc.limits.position,
            amplitude_rate=self.settings.amplitude_rate, omega_rate=self.settings.omega_rate,
            ramp_time=self.settings.ramp_time_s, velocity_limit=self._desc.limits.velocity)
        self._clamped_messages = 0
        self._published = 0

        # Reliable with some depth: a depth-1 writer would overwrite a message
        # a busy subscriber has not taken yet, and the horizons must join up.
        commands = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._trajectory_pub = self.create_publisher(
            JointTrajectory, interface.TRAJECTORY_TOPIC, commands)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(Twist, interface.CMD_VEL_TOPIC, self._on_cmd_vel, commands)
        self.create_subscription(Float64MultiArray, interface.TERRAIN_FRICTION_TOPIC,
                                 self._on_ground_estimate, 10)
        self.create_service(SetBool, interface.ENABLE_SERVICE, self._on_enable)
        # s, the previous tick; None until the first, which starts the generator's time:
        # on use_sim_time the clock reads 0 until /clock comes, and stepping the
        # generator across that gap would take an enabled gait through its whole ramp
        # in one step.
        self._last_tick: float | None = None
        self._timer = self.create_timer(1.0 / self.settings.rate_hz, self._on_tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.generator.enable(self.settings.autostart)
        self._follow(self.commander.start(self._now_s()))
        self.get_logger().info(
            f'gait_node: {len(self._joint_names)} joints, alpha={self.settings.alpha:.3f} rad '
            f'beta={self.settings.beta:.3f} rad gamma={self.settings.gamma:.3f} rad '
            f'omega={self.settings.omega:.3f} rad/s, {self.settings.rate_hz:g} Hz, '
            f'{"started" if self.settings.autostart else "waiting for ~/enable"}')

    # -- parameters -------------------------------------------------------
    def _parameter_values(self, overrides=()) -> dict:
        values = {name: self.get_parameter(name).value
                  for name in _default_parameters(self._desc)}
        values.update({p.name: p.value for p in overrides})
        return values

    def _validate_parameters(self, parameters) -> SetParametersResult:
        unknown = [p.name for p in parameters if p.name not in _DESCRIPTIONS
                   and p.name != 'use_sim_time']
        if unknown:
            return SetParametersResult(successful=False, reason=f'unknown parameters {unknown}')
        try:
            candidate = GaitSettings.from_mapping(self._parameter_values(
                [p for p in parameters if p.name in _DESCRIPTIONS]), **self._check_args)
            self.commander.check(candidate)
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        previous = self.settings
        self.settings = GaitSettings.from_mapping(self._parameter_values(), **self._check_args)
        names = {p.name for p in parameters}
        self._follow(self.commander.apply_settings(self.settings, names, self._now_s()))
        self.generator.amplitude_rate = self.settings.amplitude_rate
        self.generator.omega_rate = self.settings.omega_rate
        self.generator.ramp_time = self.settings.ramp_time_s
        if self.settings.rate_hz != previous.rate_hz:
            self._timer.cancel()
            self._timer = self.create_timer(1.0 / self.settings.rate_hz, self._on_tick)
        self.get_logger().info(f'parameters changed: {sorted(names)}')

    # -- inputs -----------------------------------------------------------
    def _on_enable(self, request, response):
        self.generator.enable(request.data)
        response.success = True
        response.message = 'gait starting' if request.data else 'gait stopping'
        self.get_logger().info(response.message)
        return response

    def _on_cmd_vel(self, msg: Twist) -> None:
        self._follow(self.commander.velocity_command(*conversions.twist_to_command(msg),
                                                     self._now_s()))

    def _on_ground_estimate(self, msg: Float64MultiArray) -> None:
        values = conversions.ground_estimate_values(msg)
        if values is None and conversions.is_coulomb_estimate(msg):
            return
        if values is None:
            self.get_logger().warning('terrain estimate without the layout '
                                      f'{",".join(interface.TERRAIN_FRICTION_LAYOUT)}: ignored',
                                      throttle_duration_sec=10.0)
            return
        self._follow(self.commander.ground_estimate(*values, self._now_s()))

    def _follow(self, decision: Decision) -> None:
        for text in decision.notes:
            self.get_logger().info(text)
        for text in decision.warnings:    # rate-limited by the commander
            self.get_logger().warning(text)
        if decision.target is not None:
            self.generator.set_target(decision.target)

    # -- outputs ----------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_tick(self) -> None:
        # One clock reading serves both the step and the stamp: the points are
        # the generator's state at exactly the stamped instant, so consecutive
        # messages join up even when the timer fires late.
        now_time = self.get_clock().now()
        now = now_time.nanoseconds * 1e-9
        self.generator.step(0.0 if self._last_tick is None else max(0.0, now - self._last_tick))
        self._last_tick = now
        self._follow(self.commander.tick(now))
        times = [self.settings.horizon_s * k / (self.settings.horizon_points - 1)
                 for k in range(self.settings.horizon_points)]
        sample = self.generator.sample(times)
        if sample.clamped:
            self._clamped_messages += 1
            self.get_logger().warn('joint references clamped to the joint limit',
                                   throttle_duration_sec=5.0)
        self._trajectory_pub.publish(conversions.sample_to_trajectory(
            sample, self._joint_names, now_time.to_msg()))
        self._published += 1

    def _publish_diagnostics(self) -> None:
        current: SerpenoidParams = self.generator.current
        level = DiagnosticStatus.WARN if self._clamped_messages else DiagnosticStatus.OK
        self._diagnostics_pub.publish(conversions.status_to_diagnostics(
            DIAGNOSTIC_NAME, 'serpenoid', level, self.generator.state.value, {
                'state': self.generator.state.value, 'envelope': self.generator.envelope,
                'alpha': current.alpha, 'beta': current.beta, 'gamma': current.gamma,
                'omega': current.omega, 'phase': self.generator.phase,
                'cmd_vel_active': self.commander.cmd_vel_active,
                'cmd_vel_saturated': self.commander.cmd_vel_saturated,
                'clamped_messages': self._clamped_messages,
                'gait_mode': self.settings.gait_mode,
                'ground_ratio': self.commander.ground.ratio,
                'ground_source': self.commander.ground.source,
                'published_messages': self._published,
            }, self.get_clock().now().to_msg()))


def main(args=None) -> int:
    return run_node(GaitNode, program='gait_node', args=args)


if __name__ == '__main__':
    sys.exit(main())
