"""energy_monitor as a process: the tracking error in /diagnostics is the live one.

The test plays a gait (trajectories as gait_node sends them: 50 Hz, points 20 ms
apart over 0.5 s) and a body that follows it 20 ms late (joint states at
100 Hz), both stamped on one synthetic clock; the monitor must report the RMS
error of that lag, not NaN.
"""
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.description import load_description

ROBOT = load_description()
NAMES = list(ROBOT.joint_names)
ALPHA, BETA, OMEGA, LAG = 0.7, 0.8, 3.0, 0.02
STATUS = 'snake_gait: energy_monitor'


def serpenoid(t):
    return 2 * ALPHA * np.sin(OMEGA * t + np.arange(len(NAMES)) * BETA)


def stamp(t):
    return Time(sec=int(t), nanosec=int(round(t % 1 * 1e9)))


@pytest.mark.slow
def test_reports_the_tracking_error_of_a_lagging_body(launch_node, ros_node):
    monitor = launch_node('snake_energy', 'energy_monitor',
                          params={'period_s': 2 * math.pi / OMEGA, 'window_s': 5.0,
                                  'publish_rate_hz': 2.0})
    monitor.wait_for_output('energy_monitor: window', timeout=30)
    states = ros_node.create_publisher(JointState, interface.JOINT_STATES_TOPIC, 50)
    trajectories = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 10)
    assert ros_node.wait_for_match(states, 20) and ros_node.wait_for_match(trajectories, 20)
    reports = []
    ros_node.create_subscription(
        DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
        lambda msg: reports.extend({kv.key: kv.value for kv in s.values}
                                   for s in msg.status if s.name == STATUS), 10)
    tick = [0]

    def publish():                       # 10 ms of the synthetic clock per call
        t = 1.0 + 0.01 * tick[0]
        if tick[0] % 2 == 0:
            points = [JointTrajectoryPoint(
                positions=serpenoid(t + dt).tolist(),
                time_from_start=Duration(sec=0, nanosec=int(round(dt * 1e9))))
                for dt in np.arange(0.0, 0.5 + 1e-9, 0.02)]
            trajectories.publish(JointTrajectory(joint_names=list(reversed(NAMES)),
                                                 points=[_reversed(p) for p in points],
                                                 header=_header(t)))
        q = serpenoid(t - LAG)
        states.publish(JointState(header=_header(t), name=NAMES, position=q.tolist(),
                                  velocity=[0.0] * len(NAMES), effort=[0.0] * len(NAMES)))
        tick[0] += 1

    ros_node.create_timer(0.01, publish)
    expected = 2 * ALPHA * math.sqrt(2) * abs(math.sin(OMEGA * LAG / 2))

    def settled():
        return any(math.isfinite(float(r.get('tracking_error_rms', 'nan')))
                   and float(r.get('periods_averaged', 0)) >= 1 for r in reports[-1:])
    assert ros_node.spin_until(settled, 60), reports[-1:] or monitor.output()
    report = reports[-1]
    assert float(report['tracking_error_rms']) == pytest.approx(expected, rel=0.05)
    assert float(report['tracking_error_percent']) == pytest.approx(
        100 * expected / (2 * ALPHA), rel=0.05)


def _header(t):
    from std_msgs.msg import Header
    return Header(stamp=stamp(t))


def _reversed(point):
    """Names in the message are head to tail: the monitor must reorder them."""
    point.positions = list(reversed(point.positions))
    return point
