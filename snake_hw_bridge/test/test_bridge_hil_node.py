"""module_emulator with ``body_model:=dynamics`` as installed (root conftest fixtures).

The virtual bus does not cross processes, so the end-to-end run uses
bridge_loopback (bridge_node and module_emulator in one process).
"""
import math
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.description import load_description
from snake_energy.energy_monitor_node import DIAGNOSTIC_NAME as MONITOR_STATUS

DESCRIPTION = load_description()


@pytest.mark.parametrize('params, reason', [
    ({'body_model': 'rigid'}, 'body_model must be one of servo, dynamics'),
    ({'body_model': 'dynamics', 'surface': 'ice'}, 'ice'),
    ({'publish_odom': True}, 'the servo body does not move the robot'),
], ids=['model', 'surface', 'odom'])
def test_bad_body_configuration_exits_with_the_reason(launch_node, params, reason):
    process = launch_node('snake_hw_bridge', 'module_emulator',
                          params={'interface': 'virtual', **params})
    assert process.wait_exit(20.0) == 2, process.output()   # a bad parameter
    assert reason in process.output() and 'Traceback' not in process.output()


def test_loopback_stack_with_the_dynamics_body_follows_a_trajectory(launch_node, ros_node):
    joint_states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC,
                                    qos=qos_profile_sensor_data)
    # Watchdogs widened: this machine's cores are shared, the test is about the wiring.
    stack = launch_node('snake_hw_bridge', 'bridge_loopback', params={
        'body_model': 'dynamics', 'surface': 'paper_fig3', 'feedback_timeout_cycles': 200,
        'status_timeout_s': 5.0, 'watchdog_timeout_s': 2.0})
    stack.wait_for_output(r'body model dynamics: .* on paper_fig3 .* 1000 Hz physics', 20.0)
    stack.wait_for_output(r'module 9 \(head\) reporting', 20.0)
    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 1)
    assert ros_node.wait_for_match(publisher, 10.0)
    target = 0.2
    message = JointTrajectory(joint_names=list(DESCRIPTION.joint_names))
    for seconds in (0, 5):
        point = JointTrajectoryPoint(positions=[target] * DESCRIPTION.n_joints)
        point.time_from_start.sec = seconds
        message.points.append(point)
    # Published until the modules enable: a single message can be lost when it
    # is sent just as the bridge's subscription matches (same pose every time).
    ros_node.create_timer(0.2, lambda: publisher.publish(message))
    assert ros_node.spin_until(lambda: 'module 8 enabled' in stack.output(), 20.0), \
        stack.output()
    # The simulated body settles on the pose; the servos then need no torque.
    assert ros_node.spin_until(
        lambda: joint_states and all(abs(q - target) < 0.01 for q in joint_states[-1].position),
        10.0), stack.output()
    last = joint_states[-1]
    assert all(math.isfinite(e) and abs(e) <= DESCRIPTION.limits.torque for e in last.effort)
    assert stack.stop(signal.SIGINT) == 0
    assert 'Traceback' not in stack.output()


# The paper's gait at the omega for 0.05 m/s on paper_efficient (servo-mode simulator).
GAIT = {'alpha': 0.7, 'beta': 0.8, 'gamma': 0.0, 'omega': 1.856}
SIM_SPEED = 0.0500       # m/s, the same gait on the simulator (snake_gait's tuner test)


@pytest.mark.slow
def test_the_energy_monitor_measures_speed_through_the_can_bridge_on_the_hil_odometry(
        launch_node, ros_node):
    statuses = {}
    body = []     # (stamp s, J, s): the emulator's account of the body's input work

    def on_diagnostics(msg):
        statuses.update({s.name: {kv.key: kv.value for kv in s.values} for s in msg.status})
        for values in statuses.values():
            if 'body_work_j' in values and msg.header.stamp.sec:
                body.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                             float(values['body_work_j']), float(values['body_time_s'])))
    ros_node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
                                 on_diagnostics, 50)
    odometry = ros_node.collect(Odometry, interface.ODOM_TOPIC, qos=10)
    stack = launch_node('snake_hw_bridge', 'bridge_loopback', params={
        'body_model': 'dynamics', 'surface': 'paper_efficient', 'publish_odom': True,
        'feedback_timeout_cycles': 200, 'status_timeout_s': 5.0, 'watchdog_timeout_s': 2.0})
    launch_node('snake_gait', 'gait_node', params={**GAIT, 'horizon_s': 0.5,
                                                    'horizon_points': 26})
    launch_node('snake_energy', 'energy_monitor', params={'window_s': 12.0})

    def measured():
        monitor = statuses.get(MONITOR_STATUS, {})
        # A window that starts after the gait's ramp (2 s) and the first period.
        return float(monitor.get('window_start_s', 'nan')) > 6.0 and \
            math.isfinite(float(monitor.get('speed', 'nan')))
    assert ros_node.spin_until(measured, 180.0), (statuses.get(MONITOR_STATUS), stack.output())
    first = odometry[0]
    assert (first.header.frame_id, first.child_frame_id) == (interface.ODOM_FRAME,
                                                             interface.BASE_FRAME)
    speed = float(statuses[MONITOR_STATUS]['speed'])
    # The bridge's 200 Hz setpoints against the simulator's 1 kHz reference, both cubic
    # Hermite between the gait's points: the same snake within a few per cent.
    assert speed == pytest.approx(SIM_SPEED, rel=0.05), statuses[MONITOR_STATUS]
    # The power the monitor measures from the joint states against the body's own
    # account over the same window (its diagnostics every 0.5 s bracket the window):
    # the modules' interval means, one joint state per SYNC, effort times displacement.
    monitor = statuses[MONITOR_STATUS]
    start = float(monitor['window_start_stamp_s'])
    end = start + float(monitor['duration_s'])
    spans = [b for b in body if start <= b[0] <= end]
    assert len(spans) >= 2, (body, start, end)
    truth = (spans[-1][1] - spans[0][1]) / (spans[-1][2] - spans[0][2])
    power_in = float(monitor['power_in'])
    print(f'HIL through the CAN bridge: {speed:.5f} m/s (simulator: {SIM_SPEED} m/s), '
          f'P_in {power_in:.4f} W, the body {truth:.4f} W')
    assert power_in == pytest.approx(truth, rel=0.05)
    assert stack.stop(signal.SIGINT) == 0


@pytest.mark.slow
def test_the_terrain_estimator_finds_the_ground_through_the_can_bridge(launch_node, ros_node):
    """Issue 13, the terrain chain across processes: bridge_loopback (the bridge and
    the module emulator with the dynamics body on paper_efficient, C_T 1, C_N 10 1/s),
    gait_node (the paper's gait at 0.05 m/s) and terrain_estimator (8 s windows every
    2 s of the bridge's joint states). The estimates whose windows lie after the gait's
    ramp (the first two are left out) are within 15 % of the ground; the figures are
    printed. Measured on the 2-core machine, three estimates in each of three runs, one
    with a busy process beside it: C_T 0.959-1.001, C_N 9.81-10.38 1/s, R^2
    0.980-0.9996 (one run before the fit compared 0.1 s means and left out
    unresolved stretches: C_T up to +14.6 %, C_N -12.7 %, R^2 0.63)."""
    from std_msgs.msg import Float64MultiArray

    ground = DESCRIPTION.surface('paper_efficient')
    estimates = ros_node.collect(Float64MultiArray, interface.TERRAIN_FRICTION_TOPIC)
    stack = launch_node('snake_hw_bridge', 'bridge_loopback', params={
        'body_model': 'dynamics', 'surface': 'paper_efficient',
        'feedback_timeout_cycles': 200, 'status_timeout_s': 5.0, 'watchdog_timeout_s': 2.0})
    stack.wait_for_output(r'module 9 \(head\) reporting', 30.0)
    launch_node('snake_gait', 'gait_node', params={**GAIT, 'horizon_s': 0.5,
                                                    'horizon_points': 26})
    estimator = launch_node('snake_sim', 'terrain_estimator',
                            params={'window_s': 8.0, 'period_s': 2.0})
    kept = 3
    assert ros_node.spin_until(lambda: len(estimates) >= 2 + kept, 150.0), \
        ([list(e.data) for e in estimates], estimator.output(), stack.output())
    columns = estimates[0].layout.dim[0].label.split(',')
    assert tuple(columns) == interface.TERRAIN_FRICTION_LAYOUT
    found = [dict(zip(columns, e.data)) for e in estimates[2:2 + kept]]
    for f in found:
        print(f"through the CAN bridge: C_T {f['c_t']:.4f}, C_N {f['c_n']:.4f} 1/s (true "
              f"{ground.c_t:g}, {ground.c_n:g}), R^2 {f['r_squared']:.4f}")
    for f in found:
        assert f['c_t'] == pytest.approx(ground.c_t, rel=0.15), found
        assert f['c_n'] == pytest.approx(ground.c_n, rel=0.15), found
    assert stack.stop(signal.SIGINT) == 0
