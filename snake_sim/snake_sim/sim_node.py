"""``ros2 run snake_sim sim_node``: the simulated snake behind the robot's ROS interface.

Same interface as ``snake_hw_bridge``'s bridge node (``snake_description.interface``):
  in   ``/joint_trajectory_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory)
  out  ``/joint_states`` (sensor_msgs/JointState), ``/diagnostics``
  srv  ``~/emergency_stop`` (std_srvs/Trigger), ``~/enable`` (std_srvs/SetBool)
plus what only a simulator knows: ``/odom`` (nav_msgs/Odometry, COM pose and
twist), ``/snake_markers`` (visualization_msgs/MarkerArray) and, with
``publish_clock``, ``/clock``.

The dynamics core (:class:`snake_sim.core.SnakeStepper`, servo mode) runs at
``physics_rate_hz`` in batches: a wall-clock timer at ``publish_rate_hz`` runs
the steps that are due (:class:`snake_sim.core.pacing.RealTimePacer`),
sampling the latest trajectory at every physics step
(:class:`snake_sim.core.trajectory_buffer.TrajectoryBuffer`), and publishes the
state every ``physics_rate_hz / publish_rate_hz`` steps, stamped with its
simulated time: positions at that instant, velocities and efforts averaged over the
steps since the previous message, as the robot's modules report them
(:mod:`snake_description.interval_means`). Parameters: :class:`snake_sim.core.sim_settings.SimSettings`.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from snake_description import interface
from snake_description.description import load_description
from snake_description.node_runner import run_node
from snake_energy.core.energy_ledger import EnergyLedger

from . import conversions
from .core.pacing import RealTimePacer
from .core.sim_settings import LIVE_PARAMETERS, SimSettings
from .core.trajectory_buffer import ReferenceStatus, TrajectoryBuffer, TrajectoryError

DIAGNOSTIC_NAME = 'snake_sim: sim_node'
QUEUE_DEPTH = 100
# Below this fraction of the asked real-time factor the diagnostics warn.
RTF_WARN_FRACTION = 0.9

_PARAMETER_HELP = {
    'physics_rate_hz': 'Hz (simulated), fixed physics step rate; read-only',
    'publish_rate_hz': 'Hz (simulated), /joint_states and /odom rate; divides physics_rate_hz',
    'markers_rate_hz': 'Hz (wall), /snake_markers rate, 0 = off; read-only',
    'diagnostics_rate_hz': 'Hz (wall), /diagnostics rate; read-only',
    'surface': "surface name from the description, '' = its default; settable at run time",
    'c_t': '1/s, tangential viscous coefficient, 0 = from the surface; settable at run time',
    'c_n': '1/s, normal viscous coefficient, 0 = from the surface; settable at run time',
    'friction': 'viscous or coulomb; read-only',
    'paper_torque': "the paper's m L^2/3 friction torque instead of m L^2/12; read-only",
    'links': 'number of links, 0 = description; read-only',
    'link_length': 'm, link length, 0 = description; read-only',
    'link_mass': 'kg, link mass, 0 = description; read-only',
    'real_time_factor': 'simulated s per wall s (> 0)',
    'publish_clock': 'publish /clock and stamp with sim time from 0; read-only',
    'command_timeout_s': 's without a trajectory before the pose is held',
    'input_wait_s': 's (wall), with /clock: wait this long for the next trajectory at the '
                    'input horizon (the last one\'s end, or two stream intervals past the '
                    'newest), sim time standing still; 0 = never',
}


class SimNode(Node):

    def __init__(self, **kwargs):
        super().__init__('sim_node', **kwargs)
        for name, value in SimSettings.defaults().items():
            # Dynamic typing lets '100' stand for 100.0; SimSettings checks the values.
            self.declare_parameter(name, value, ParameterDescriptor(
                description=_PARAMETER_HELP[name], read_only=name not in LIVE_PARAMETERS,
                dynamic_typing=isinstance(value, float)))
        self.settings = SimSettings.from_mapping(self._parameter_values())
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.robot = self.settings.robot(load_description())
        self.stepper = self.settings.stepper(self.robot)
        self.buffer = TrajectoryBuffer(self.robot.joint_names,
                                       timeout_s=self.settings.command_timeout_s,
                                       position_limit=self.robot.limits.position,
                                       velocity_limit=self.robot.limits.velocity)
        self.pacer = RealTimePacer(self.settings.dt, self.settings.real_time_factor)
        self.ledger = EnergyLedger()
        self.sim_clock = conversions.SimClock()   # wall mode: anchored at the first tick
        self._first_tick = True
        self._waiting_since: float | None = None   # monotonic s, waiting for input at this end
        self._waited_horizon_s: float | None = None  # the input horizon waited at (once each)
        self._stale_checked_s: float | None = None  # the staleness time cut at (once each)
        self.input_waits = 0                       # waits begun
        self.input_wait_total_s = 0.0              # wall s spent waiting
        self._diagnostics_sim_time: float | None = None   # sim s of the last status sent
        self._steps = 0          # physics steps since reset; sim time = steps * dt
        self._resets = 0         # divergences recovered by a reset
        self._last_error = ''
        self._state = self.stepper.state
        self.ledger.add(self._state.t, self._state.power_in, self._state.power_loss,
                        self._state.kinetic_energy)

        # Reliable serves reliable and best-effort subscribers alike; deep
        # (1 s of output, 2 s of 50 Hz input) so that a subscriber or this
        # node busy for a moment loses nothing: a lost trajectory leaves a gap
        # in the reference.
        reliable = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self._joint_states_pub = self.create_publisher(
            JointState, interface.JOINT_STATES_TOPIC, reliable)
        self._odom_pub = self.create_publisher(Odometry, interface.ODOM_TOPIC, reliable)
        self._markers_pub = self.create_publisher(MarkerArray, interface.MARKERS_TOPIC, 1)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        self._clock_pub = (self.create_publisher(Clock, '/clock', reliable)
                           if self.settings.publish_clock else None)
        self.create_subscription(JointTrajectory, interface.TRAJECTORY_TOPIC,
                                 self._on_trajectory, reliable)
        self.create_service(Trigger, interface.EMERGENCY_STOP_SERVICE, self._on_emergency_stop)
        self.create_service(SetBool, interface.ENABLE_SERVICE, self._on_enable)
        # The pacing timers run on the steady clock: on use_sim_time this node's
        # clock is the /clock it publishes itself, which only the tick advances.
        steady = self._steady_clock = RclClock(clock_type=ClockType.STEADY_TIME)
        if self.get_parameter('use_sim_time').value and not self.settings.publish_clock:
            raise ValueError('use_sim_time needs publish_clock:=true (this node makes the '
                             '/clock)')
        self.create_timer(1.0 / self.settings.publish_rate_hz, self._on_tick, clock=steady)
        self.create_timer(1.0 / self.settings.diagnostics_rate_hz, self._publish_diagnostics,
                          clock=steady)
        if self.settings.markers_rate_hz > 0:
            self.create_timer(1.0 / self.settings.markers_rate_hz, self._publish_markers,
                              clock=steady)
        surface = self.surface = self.settings.ground(self.robot)
        self.get_logger().info(
            f'sim_node: {self.robot.n_links} links x {self.robot.link.length:g} m x '
            f'{self.robot.link.mass:g} kg, {self.settings.friction} friction on '
            f'{surface.name} (C_T {surface.c_t:g}, C_N {surface.c_n:g} 1/s), physics '
            f'{self.settings.physics_rate_hz:g} Hz, publish {self.settings.publish_rate_hz:g} Hz, '
            f'real-time factor {self.settings.real_time_factor:g}'
            f'{", publishing /clock" if self.settings.publish_clock else ""}')

    # -- parameters -------------------------------------------------------
    def _parameter_values(self, overrides=()) -> dict:
        values = {name: self.get_parameter(name).value for name in SimSettings.defaults()}
        values.update({p.name: p.value for p in overrides if p.name in values})
        return values

    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            SimSettings.from_mapping(self._parameter_values(parameters)).ground(self.robot)
        except (ValueError, TypeError) as error:     # DescriptionError is a ValueError
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        self.settings = SimSettings.from_mapping(self._parameter_values())
        self.pacer.set_real_time_factor(self.settings.real_time_factor)
        self.buffer.timeout_s = self.settings.command_timeout_s
        ground = self.settings.ground(self.robot)
        if ground != self.surface:
            self.surface = ground
            self.stepper.set_ground(ground)
            self.get_logger().info(f'ground now {ground.name} (C_T {ground.c_t:g}, '
                                   f'C_N {ground.c_n:g} 1/s) from sim time {self.sim_time:.3f} s')

    # -- inputs -----------------------------------------------------------
    @property
    def sim_time(self) -> float:
        """s since reset."""
        return self._steps * self.settings.dt

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            names, times, positions, velocities = conversions.trajectory_arrays(msg)
            self.buffer.accept(self.sim_time, names, times, positions, velocities,
                               start_s=self._trajectory_start(msg.header.stamp),
                               current_positions=self._state.joint_positions)
        except TrajectoryError as error:
            self.get_logger().warn(f'trajectory rejected: {error}', throttle_duration_sec=2.0)

    def _trajectory_start(self, stamp) -> float | None:
        """Sim time (s) of a trajectory stamp; None for the zero stamp (start on receipt).

        The stamp is on the sender's clock: wall time, which our stamps follow
        (the epoch is re-anchored with the pacer), or with /clock our sim time.
        While the physics is behind (catching up), a new trajectory starts ahead
        of it and the older trajectories' points still fill the gap.
        """
        stamp_ns = conversions.stamp_to_ns(stamp)
        return None if stamp_ns == 0 else self.sim_clock.seconds(stamp_ns)

    def _on_emergency_stop(self, request, response):
        self.buffer.emergency_stop()
        self.get_logger().warn('emergency stop: holding the pose until ~/enable true')
        response.success, response.message = True, 'emergency stop latched: holding pose'
        return response

    def _on_enable(self, request, response):
        self.buffer.set_enabled(request.data)
        response.success = True
        response.message = 'enabled: following trajectories' if request.data \
            else 'disabled: holding pose'
        self.get_logger().info(response.message)
        return response

    # -- physics ----------------------------------------------------------
    def _on_tick(self) -> None:
        now = time.monotonic()
        if self._first_tick and not self.settings.publish_clock:
            # Without /clock the stamps are on the wall clock from the first tick on,
            # never re-anchored: a machine too slow for real time stamps late (use /clock).
            self.sim_clock.anchor(self.get_clock().now().nanoseconds, self.sim_time)
        self._first_tick = False
        due = self._steps_with_input(self.pacer.steps_due(now, self.sim_time), now)
        started = time.perf_counter()
        per_publish = self.settings.steps_per_publish
        while due > 0:
            batch = min(due, per_publish - self._steps % per_publish)
            self._advance(batch)
            due -= batch
            if self._steps % per_publish == 0:
                self._publish_state()
        self.pacer.record(time.monotonic(), self.sim_time, time.perf_counter() - started)

    def _steps_with_input(self, due: int, now: float) -> int:
        """``due`` cut at the input horizon, with /clock: the sim waits (up to
        ``input_wait_s`` wall s, once per horizon) for the next trajectory rather than run
        past it, so a gait late on a busy machine leaves the physics as it is. The horizon
        is the end of the buffered trajectory, or while a sender streams them, two of its
        intervals past the newest (TrajectoryBuffer.stream_horizon_s): the body never runs
        ahead on a prediction the gait may have revised (its start from straight above all)."""
        due = self._steps_before_stale(due)
        horizon_s = self._input_horizon_s()
        covered = due
        if horizon_s is not None and self.settings.publish_clock and self.settings.input_wait_s > 0 \
                and horizon_s != self._waited_horizon_s:
            # steps that end at or before the horizon (each samples its reference at
            # its end: _advance)
            covered = int(np.floor(horizon_s / self.settings.dt + 1e-6)) - self._steps
        if covered > 0 or due == 0:
            if self._waiting_since is not None:
                self.input_wait_total_s += now - self._waiting_since
                self._waiting_since = None
            if 0 < covered < due:
                # The physics reaches the horizon in this tick: the wait begins now, so the
                # status published at this sim instant (one per instant) says so.
                self._waiting_since = now
                self.input_waits += 1
            return min(due, covered)
        if self._waiting_since is None:
            self._waiting_since = now
            self.input_waits += 1
        if now - self._waiting_since < self.settings.input_wait_s:
            return 0
        self.input_wait_total_s += now - self._waiting_since
        self._waiting_since, self._waited_horizon_s = None, horizon_s   # the input really ended
        # A sender that slowed down (gait_node's rate_hz) or stopped: its old pace would
        # hold the physics at every message; three new trajectories set the new one.
        self.buffer.forget_stream_pace()
        return due

    def _steps_before_stale(self, due: int) -> int:
        """With /clock: ``due`` cut where the trajectory would go stale, once per
        trajectory received. A tick that catches up on many steps would otherwise run past
        the command timeout before this node's executor has taken the trajectory already
        waiting for it (seen starved: a one-step hold, dq_ref = 0, a -30 W torque spike);
        the next tick runs on if none came, and the sim holds as the timeout says."""
        stale_s = self.buffer.stale_after_s
        if not self.settings.publish_clock or stale_s is None or stale_s == self._stale_checked_s:
            return due
        fresh_steps = int(np.floor(stale_s / self.settings.dt + 1e-6)) - self._steps
        if due > fresh_steps:
            self._stale_checked_s = stale_s
            return max(fresh_steps, 0)
        return due

    def _input_horizon_s(self) -> float | None:
        """Sim s the physics may run to on the input it has: the last buffered trajectory
        point, or the stream's horizon if nearer; None when not following one."""
        end_s = self.buffer.end_s
        if end_s is None or not self.buffer.enabled or self.buffer.status is ReferenceStatus.ESTOP:
            return None
        stream_s = self.buffer.stream_horizon_s
        return end_s if stream_s is None else min(end_s, stream_s)

    def _advance(self, steps: int) -> None:
        """Run ``steps`` physics steps, each tracking the reference sampled at its end
        (the stepper takes the previous step's as its start)."""
        times = (self._steps + 1 + np.arange(steps)) * self.settings.dt
        reference = self.buffer.sample(times, self._state.joint_positions)
        try:
            self.stepper.step_many(reference.q, reference.dq)
        except FloatingPointError as error:
            self._resets += 1
            self._last_error = str(error)
            self.get_logger().error(f'{error}; resetting to the straight pose')
            self.stepper.reset()
            self.buffer.forget_reference()
        self._steps += steps

    def _publish_state(self) -> None:
        state = self._state = self.stepper.state
        t = self.sim_time
        self.ledger.add(t, state.power_in, state.power_loss, state.kinetic_energy)
        stamp = self.sim_clock.stamp(t)
        if self._clock_pub is not None:
            self._clock_pub.publish(conversions.clock(stamp))
        self._joint_states_pub.publish(conversions.joint_state(
            state, self.robot.joint_names, stamp, self.stepper.interval_means.take()))
        self._odom_pub.publish(conversions.odometry(state, stamp))

    def _publish_markers(self) -> None:
        self._markers_pub.publish(conversions.body_markers(
            self._state, self.robot.link.length, self.robot.link.width,
            self.sim_clock.stamp(self.sim_time)))

    def _publish_diagnostics(self) -> None:
        if self.sim_time == self._diagnostics_sim_time:
            return    # waiting for input: one stamp, one status (a repeat reads as a restart)
        self._diagnostics_sim_time = self.sim_time
        status = self.buffer.status
        rtf = self.pacer.measured_real_time_factor
        slow = rtf < RTF_WARN_FRACTION * self.settings.real_time_factor
        if status is ReferenceStatus.ESTOP or self._resets:
            level = DiagnosticStatus.ERROR
        elif status.holds_pose or slow:
            level = DiagnosticStatus.WARN
        else:
            level = DiagnosticStatus.OK
        message = status.value + (f', real-time factor {rtf:.2f} is low' if slow else '')
        ledger = self.ledger
        self._diagnostics_pub.publish(conversions.diagnostics(
            DIAGNOSTIC_NAME, level, message, {
                'state': status.value,
                'sim_time_s': self.sim_time,
                'real_time_factor': rtf,
                'real_time_factor_target': self.settings.real_time_factor,
                'physics_load': self.pacer.load,
                'physics_rate_hz': self.settings.physics_rate_hz,
                'surface': self.surface.name, 'friction': self.settings.friction,
                'c_t': self.surface.c_t, 'c_n': self.surface.c_n,
                'total_mass': self.robot.total_mass,
                'overruns': self.pacer.overruns,
                'behind_target_s': self.pacer.behind_target_s,
                'input_waits': self.input_waits,
                'input_wait_total_s': self.input_wait_total_s + (
                    time.monotonic() - self._waiting_since if self._waiting_since else 0.0),
                'trajectories_accepted': self.buffer.accepted,
                'trajectories_rejected': self.buffer.rejected,
                'last_rejection': self.buffer.last_error,
                'stale_events': self.buffer.stale_events,
                'clipped_points': self.buffer.clipped_points,
                'limited_samples': self.buffer.limited_samples,
                'resets': self._resets,
                'power_in_W': self._state.power_in,
                'power_loss_W': self._state.power_loss,
                'kinetic_energy_J': ledger.kinetic_energy,
                'input_energy_J': ledger.input_energy,
                'dissipated_energy_J': ledger.dissipated_energy,
                'kinetic_energy_integral_Js': ledger.kinetic_energy_integral,
                'energy_balance_residual_J': ledger.balance_residual,
            }, self.sim_clock.stamp(self.sim_time)))


def main(args=None):
    return run_node(SimNode, program='sim_node', args=args)


if __name__ == '__main__':
    sys.exit(main())
