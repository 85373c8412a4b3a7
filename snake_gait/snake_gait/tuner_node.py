"""``ros2 run snake_gait gait_tuner``: the snake tunes its own gait at a commanded speed.

Runs :class:`snake_gait.core.tuning_session.TuningSession` (the policy: when a trial
has settled, when it is measured, when to stop) around
:class:`snake_gait.core.tuner.GaitTuner` (SPSA on the power needed at
``target_speed``). It sets the gait node's ``alpha``, ``beta``, ``gamma`` and
``omega`` through that node's parameter service, so the gait node's own validation
and slew limits stay in force, and it starts from the gait the gait node runs when
``~/enable`` comes (its omega; if the wave stands, the description's calibration for
``target_speed``).

Reads ``/diagnostics``: the gait node's status (its current gait: the slew is over
when it equals the trial's), the energy monitor's (``window_start_stamp_s``,
``periods_averaged``, ``power_in`` W, ``speed`` m/s: the net speed over whole periods,
from /odom in the sim stack or a measured /odom on the robot) and every other
status: any ERROR (a fault, the bridge's e-stop) stops the run and sets the best
gait measured so far (or the start gait).

Services: ``~/enable`` (std_srvs/SetBool: true starts or goes on, false stops at
the best gait so far), ``~/reset`` (std_srvs/Trigger: forget every trial).
Publishes ``~/best`` and ``~/history`` (std_msgs/Float64MultiArray, rows of
:data:`TRIAL_LAYOUT`, history latched; ``snake_description.interface``) and a
``/diagnostics`` status 'snake_gait: gait_tuner'. ``record`` records both by default;
``study tuner-path --bag BAG`` draws the run over the model's power map.
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool, Trigger

from snake_description import conversions, interface
from snake_description.description import load_description
from snake_description.node_runner import run_node
from snake_description.parameter_checks import interval_parameter, positive_parameter
from snake_energy.energy_monitor_node import DIAGNOSTIC_NAME as MONITOR_STATUS

from .core.serpenoid import SerpenoidParams
from .core.tuner import GaitTuner, Trial, TunerBounds
from .core.tuning_session import MonitorWindow, TuningSession, TuningState
from .gait_node import DIAGNOSTIC_NAME as GAIT_STATUS

DIAGNOSTIC_NAME = 'snake_gait: gait_tuner'
TRIAL_LAYOUT = interface.TUNER_TRIAL_LAYOUT
STATUS_PERIOD_S = 1.0

_PARAMETERS = {
    'target_speed': (0.05, 'm/s, the forward speed the tuned gait must hold'),
    'trials': (40, 'trials (gaits measured) before the run ends at the best'),
    'settle_periods': (2.0, 'gait periods discarded after the gait node reached a trial gait'),
    'measure_periods': (1, 'whole periods the monitor must average for a measurement'),
    'alpha_bounds': ([0.05, 0.75], 'rad, [low, high]: the trust region of alpha'),
    'beta_bounds': ([0.3, 1.6], 'rad, [low, high]: the trust region of beta'),
    'gait_node': ('/gait_node', 'the gait node whose parameters are tuned'),
    'seed': (0, 'SPSA perturbation seed (reproducible runs)'),
}


class GaitTunerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('gait_tuner', **kwargs)
        for name, (default, text) in _PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True))
        p = {name: self.get_parameter(name).value for name in _PARAMETERS}
        self._robot = load_description()
        self._target_speed = positive_parameter('target_speed', p['target_speed'])
        self._bounds = TunerBounds(alpha=interval_parameter('alpha_bounds', p['alpha_bounds']),
                                   beta=interval_parameter('beta_bounds', p['beta_bounds']),
                                   position_limit=self._robot.limits.position,
                                   velocity_limit=self._robot.limits.velocity)
        self._session_args = dict(trials=p['trials'], settle_periods=p['settle_periods'],
                                  measure_periods=p['measure_periods'])
        TuningSession.check(**self._session_args)
        self._seed = int(p['seed'])
        self._session: TuningSession | None = None
        self._gait_now: SerpenoidParams | None = None
        gait_node = p['gait_node'].rstrip('/')
        self._gait_client = self.create_client(SetParameters, f'{gait_node}/set_parameters')
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._best_pub = self.create_publisher(Float64MultiArray, '~/best', latched)
        self._history_pub = self.create_publisher(Float64MultiArray, '~/history', latched)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
                                 self._on_diagnostics, 50)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(STATUS_PERIOD_S, self._publish_status)
        self.get_logger().info(
            f'gait_tuner: target {self._target_speed:g} m/s, {p["trials"]} trials, alpha in '
            f'{self._bounds.alpha}, beta in {self._bounds.beta} rad; tuning {gait_node}; '
            f'waiting for ~/enable')

    # -- operator -----------------------------------------------------------------------
    def _on_enable(self, request, response):
        if request.data:
            if self._session is None:
                missing = ('no gait node status yet' if self._gait_now is None else
                           None if self._gait_client.service_is_ready() else
                           "the gait node's parameter service is not there yet")
                if missing:
                    response.success, response.message = False, missing
                    return response
                self._session = self._new_session(self._gait_now)
            self._send(self._session.enable())
        elif self._session is not None:
            self._send(self._session.disable())
        response.success = True
        response.message = self._session.reason if self._session else 'not started'
        self.get_logger().info(f'~/enable {request.data}: {response.message}')
        return response

    def _on_reset(self, _request, response):
        if self._session is not None:
            self._session.reset()
            self._session = None        # the next enable starts from the gait running then
        response.success, response.message = True, 'history cleared'
        self._publish_results()
        return response

    def _new_session(self, running: SerpenoidParams) -> TuningSession:
        omega = running.omega if running.omega > 0 else (
            self._target_speed / self._robot.gait.speed_per_omega)
        start = SerpenoidParams(running.alpha, running.beta, running.gamma, omega)
        return TuningSession(
            lambda: GaitTuner(self._target_speed, start, self._bounds, seed=self._seed),
            start, **self._session_args)

    # -- the stack ------------------------------------------------------------------------
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        stamp_s = conversions.time_to_seconds(msg.header.stamp)
        for status in msg.status:
            if status.name == DIAGNOSTIC_NAME:
                continue
            values = {kv.key: kv.value for kv in status.values}
            if status.name == GAIT_STATUS:
                self._on_gait_status(values, stamp_s)
            elif status.name == MONITOR_STATUS:
                self._on_monitor_status(values)
            if status.level == DiagnosticStatus.ERROR and self._session is not None:
                gait = self._session.fault(f'{status.name}: {status.message}')
                if gait is not None:
                    self.get_logger().error(f'{self._session.reason}; setting the best gait')
                    self._send(gait)

    def _on_gait_status(self, values: dict, stamp_s: float) -> None:
        try:
            self._gait_now = SerpenoidParams(*(float(values[k]) for k in
                                               ('alpha', 'beta', 'gamma', 'omega')))
        except (KeyError, ValueError):
            return
        if self._session is not None:
            self._session.gait_status(self._gait_now, stamp_s)

    def _on_monitor_status(self, values: dict) -> None:
        if self._session is None:
            return
        try:
            # The window's start on the stamps' clock: the gait node's status stamps are
            # on it (window_start_s counts from the monitor's first message: on the wall
            # clock, 1.7e9 s apart, and no window would ever start after a settle).
            window = MonitorWindow(float(values['window_start_stamp_s']),
                                   int(values['periods_averaged']),
                                   float(values['power_in']), float(values['speed']))
        except (KeyError, ValueError):
            return
        if not (math.isfinite(window.start_s) and math.isfinite(window.speed)):
            return
        tried = len(self._session.history)
        gait = self._session.monitor_window(window)
        if len(self._session.history) > tried:
            trial = self._session.history[-1]
            self.get_logger().info(
                f'trial {len(self._session.history)}: alpha {trial.gait.alpha:.4f} beta '
                f'{trial.gait.beta:.4f} omega {trial.gait.omega:.4f}: P_in '
                f'{trial.power_in:.5f} W at {trial.speed:.5f} m/s (cost {trial.cost:.5f} W)')
            self._publish_results()
        self._send(gait)

    # -- outputs --------------------------------------------------------------------------
    def _send(self, gait: SerpenoidParams | None) -> None:
        if gait is None:
            return
        if not self._gait_client.service_is_ready():
            self._session.gait_refused('the gait node\'s parameter service is not there')
            self.get_logger().error(self._session.reason)
            return
        request = SetParameters.Request(parameters=[
            Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                      double_value=float(getattr(gait, name))))
            for name in ('alpha', 'beta', 'gamma', 'omega')])
        self._gait_client.call_async(request).add_done_callback(self._on_set_done)

    def _on_set_done(self, future) -> None:
        refused = [r.reason for r in future.result().results if not r.successful]
        if refused and self._session is not None:
            self._session.gait_refused('; '.join(refused))
            self.get_logger().error(self._session.reason)

    def _publish_results(self) -> None:
        history = self._session.history if self._session else []
        self._history_pub.publish(_trial_rows(history))
        best = self._session.best if self._session else None
        self._best_pub.publish(_trial_rows([best] if best else []))

    def _publish_status(self) -> None:
        session = self._session
        state = session.state if session else TuningState.IDLE
        values = {'state': state.value, 'trials_done': len(session.history) if session else 0,
                  'target_speed': self._target_speed}
        best = session.best if session else None
        if best is not None:
            values.update({f'best_{k}': v for k, v in zip(TRIAL_LAYOUT, _trial_values(best))})
        if session is not None and session.trial_gait is not None:
            values.update({f'trial_{k}': getattr(session.trial_gait, k)
                           for k in ('alpha', 'beta', 'gamma', 'omega')})
        level = DiagnosticStatus.WARN if state is TuningState.STOPPED else DiagnosticStatus.OK
        self._diagnostics_pub.publish(conversions.status_to_diagnostics(
            DIAGNOSTIC_NAME, 'gait tuner', level,
            session.reason if session else 'waiting for ~/enable', values,
            self.get_clock().now().to_msg()))


def _trial_values(trial: Trial) -> list[float]:
    g = trial.gait
    return [g.alpha, g.beta, g.gamma, g.omega, trial.power_in, trial.speed, trial.cost]


def _trial_rows(trials: list[Trial]) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='trial', size=len(trials),
                                          stride=len(trials) * len(TRIAL_LAYOUT)),
                      MultiArrayDimension(label=','.join(TRIAL_LAYOUT), size=len(TRIAL_LAYOUT),
                                          stride=len(TRIAL_LAYOUT))]
    msg.data = [v for t in trials for v in _trial_values(t)]
    return msg


def main(args=None) -> int:
    return run_node(GaitTunerNode, program='gait_tuner', args=args)


if __name__ == '__main__':
    sys.exit(main())
