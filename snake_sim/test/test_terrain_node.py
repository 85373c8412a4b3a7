"""The installed ``terrain_estimator`` as its own process, fed /joint_states by this test.

The joint states are a recorded servo-mode run on paper_fig3 (C_T 12, C_N 20 1/s; the
node's search starts from the default ground, C_T 1, C_N 10), stamped as recorded and
published at twice real time: the node's windows go by message stamps.
"""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from snake_description import interface
from snake_description.description import load_description
from snake_description.interface import DIAGNOSTICS_TOPIC, JOINT_STATES_TOPIC
from snake_gait.core import SerpenoidParams
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import joint_states_of, simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
NAME = 'snake_sim: terrain_estimator'
PARAMS = {'window_s': 5.0, 'period_s': 2.0, 'stale_after_s': 1.0, 'publish_rate_hz': 5.0}


def recorded(surface: str, duration_s: float = 12.0, kind: str = 'viscous'):
    ground = DESCRIPTION.surface(surface)
    run = simulate(SnakeModel.from_description(DESCRIPTION),
                   FrictionModel.from_surface(ground, kind=kind),
                   SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=3.0),
                   duration=duration_s, dt=1e-3, mode='servo',
                   servo=ServoModel.from_description(DESCRIPTION), record=True)
    return joint_states_of(run.trajectory, 10)


def latest(statuses):
    return {kv.key: kv.value for kv in statuses[-1].status[0].values} if statuses else {}


BASE_NS = 1_700_000_000 * 10**9     # the recordings' stamps start here


def feed(ros_node, publisher, recording, bad_sample=None):
    """Publish a recording (t, q, dq, tau) stamped as recorded, at 200 Hz of stamps (twice
    real time); sample ``bad_sample`` with NaN efforts. (timer, [samples sent])."""
    t, q, dq, tau = recording
    names = list(DESCRIPTION.joint_names)
    sent = [0]

    def publish():
        for _ in range(2):
            k = sent[0]
            if k >= len(t):
                return
            msg = JointState(name=names, position=list(q[k]), velocity=list(dq[k]),
                             effort=list(tau[k]))
            if k == bad_sample:             # left out, counted
                msg.effort = [math.nan] * len(names)
            ns = BASE_NS + int(round(t[k] * 1e9))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
            publisher.publish(msg)
            sent[0] += 1
    return ros_node.create_timer(0.01, publish), sent


@pytest.mark.slow
def test_the_node_estimates_the_ground_of_the_joint_states_it_hears(ros_node, launch_node):
    t, q, dq, tau = recorded('paper_fig3')
    node = launch_node('snake_sim', 'terrain_estimator', params=PARAMS)
    node.wait_for_output('terrain_estimator: window 5 s', timeout=60)
    publisher = ros_node.create_publisher(JointState, JOINT_STATES_TOPIC, QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    arrays = ros_node.collect(Float64MultiArray, '/terrain_estimator/friction')
    poses = ros_node.collect(Odometry, interface.MODEL_ODOM_TOPIC, qos=QoSProfile(depth=200))
    statuses = []
    ros_node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, lambda m: statuses.append(m)
                                 if m.status and m.status[0].name == NAME else None, 50)
    assert ros_node.wait_for_match(publisher, 20)
    timer, sent = feed(ros_node, publisher, (t, q, dq, tau), bad_sample=100)
    assert ros_node.spin_until(lambda: len(arrays) >= 2, 120), (len(arrays), sent, node.output())
    ros_node.destroy_timer(timer)
    c_t, c_n, c_t_std, c_n_std, r_squared = arrays[-1].data
    assert arrays[-1].layout.dim[0].label == 'c_t,c_n,c_t_relative_std,c_n_relative_std,r_squared'
    assert c_t == pytest.approx(12.0, rel=0.02) and c_n == pytest.approx(20.0, rel=0.02)
    assert r_squared > 0.999 and 0 < c_n_std < 0.01
    # The model odometry of each window, joined into one track at 20 Hz of stamps.
    assert ros_node.spin_until(lambda: len(poses) >= 2, 10)
    assert (poses[0].header.frame_id, poses[0].child_frame_id) == (interface.ODOM_FRAME,
                                                                   interface.BASE_FRAME)
    stamps = np.array([p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in poses])
    assert np.allclose(np.diff(stamps), 0.05, atol=1e-6), np.diff(stamps)
    # from the burn-in (1 s) after the first window's first sample (the first few sent
    # may go before the subscription matched)
    assert 1.0 <= stamps[0] - BASE_NS * 1e-9 - t[0] < 2.0, stamps[0] - BASE_NS * 1e-9
    travelled = np.hypot(poses[-1].pose.pose.position.x - poses[0].pose.pose.position.x,
                         poses[-1].pose.pose.position.y - poses[0].pose.pose.position.y)
    assert travelled > 0.01

    assert ros_node.spin_until(lambda: latest(statuses).get('state') == 'ok'
                               and int(latest(statuses)['estimates']) >= 2, 30), statuses[-1:]
    values = latest(statuses)
    assert float(values['c_t']) == pytest.approx(12.0, rel=0.02)
    assert int(values['refused_samples']) == 1
    # Silent joint states: stale, the estimate kept.
    assert ros_node.spin_until(lambda: latest(statuses).get('state') == 'stale', 30)
    assert float(latest(statuses)['c_n']) == pytest.approx(20.0, rel=0.02)
    assert node.stop() == 0


@pytest.mark.slow
def test_with_friction_coulomb_the_node_finds_mu(ros_node, launch_node):
    """friction:=coulomb on a recording of Coulomb ground (paper_efficient: mu_T 0.1,
    mu_N 1): mu_T, mu_N within 15 % in the Coulomb layout, which gait_node leaves alone."""
    recording = recorded('paper_efficient', kind='coulomb')
    node = launch_node('snake_sim', 'terrain_estimator', params={**PARAMS, 'friction': 'coulomb'})
    node.wait_for_output('coulomb friction, search from 0.1, 1', timeout=60)
    publisher = ros_node.create_publisher(JointState, JOINT_STATES_TOPIC, QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    arrays = ros_node.collect(Float64MultiArray, '/terrain_estimator/friction')
    assert ros_node.wait_for_match(publisher, 20)
    timer, sent = feed(ros_node, publisher, recording)
    # A Coulomb fit runs slower than the data arrive (bench_terrain --friction coulomb).
    assert ros_node.spin_until(lambda: len(arrays) >= 1, 280), (sent, node.output())
    ros_node.destroy_timer(timer)
    mu_t, mu_n, _, _, r_squared = arrays[0].data
    assert arrays[0].layout.dim[0].label == ','.join(interface.TERRAIN_COULOMB_LAYOUT)
    print(f'Coulomb node: mu_T {mu_t:.4f}, mu_N {mu_n:.4f} (true 0.1, 1), R^2 {r_squared:.5f}')
    assert mu_t == pytest.approx(0.1, rel=0.15) and mu_n == pytest.approx(1.0, rel=0.15)
    assert r_squared > 0.99


@pytest.mark.slow
def test_the_estimate_follows_the_ground_the_simulator_is_put_on(ros_node, launch_node):
    """sim_node's ground changed at run time (paper_efficient -> low_ratio -> C_T/C_N
    0.3), the paper's gait from gait_node, terrain_estimator on the sim's joint states:
    each new ground is found within 10 % in at most 5 gait periods of stamps."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    gait = {'alpha': 0.7, 'beta': 0.8, 'gamma': 0.0, 'omega': 1.856}
    period_s = 2 * math.pi / gait['omega']
    launch_node('snake_sim', 'sim_node', params={'surface': 'paper_efficient'})
    launch_node('snake_gait', 'gait_node', params=gait)
    launch_node('snake_sim', 'terrain_estimator', params={'window_s': 8.0, 'period_s': 2.0})
    estimates = ros_node.collect(Float64MultiArray, '/terrain_estimator/friction')
    stamps = []
    ros_node.create_subscription(JointState, JOINT_STATES_TOPIC, lambda m: stamps.append(
        m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec), QoSProfile(
            depth=200, reliability=ReliabilityPolicy.BEST_EFFORT))

    def found(c_t, c_n):
        return lambda: bool(estimates) and \
            estimates[-1].data[0] == pytest.approx(c_t, rel=0.10) and \
            estimates[-1].data[1] == pytest.approx(c_n, rel=0.10)
    start = DESCRIPTION.surface('paper_efficient')
    assert ros_node.spin_until(found(start.c_t, start.c_n), 120), estimates[-1:]
    low = DESCRIPTION.surface('low_ratio')
    for change, (c_t, c_n) in (({'surface': 'low_ratio'}, (low.c_t, low.c_n)),
                               ({'c_t': 3.0, 'c_n': 10.0}, (3.0, 10.0))):
        answer = ros_node.call(SetParameters, '/sim_node/set_parameters', SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in change.items()]))
        assert all(r.successful for r in answer.results), answer
        changed_at = stamps[-1]
        assert ros_node.spin_until(found(c_t, c_n), 120), (change, estimates[-1].data)
        periods = (stamps[-1] - changed_at) / period_s
        print(f'ground {change}: found C_T {estimates[-1].data[0]:.4g}, C_N '
              f'{estimates[-1].data[1]:.4g} 1/s (true {c_t:g}, {c_n:g}) '
              f'{periods:.1f} gait periods after the change')
        assert periods <= 5.0


@pytest.mark.parametrize('param, value, message', [
    ('window_s', -1.0, 'window_s must be a number > 0'),
    ('burn_in_s', 9.0, 'must be shorter than window_s'),
    ('surface', 'ice', 'ice'),
    ('friction', 'sand', "friction must be one of ('viscous', 'coulomb')"),
])
def test_a_bad_parameter_gives_one_line_and_exit_2(launch_node, param, value, message):
    node = launch_node('snake_sim', 'terrain_estimator', params={param: value})
    assert node.wait_exit(60) == 2, node.output()
    assert message in node.output()
