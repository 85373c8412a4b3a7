"""sim_node as a separate process: the robot's ROS interface, driven from a test node."""
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.description import load_description

ROBOT = load_description()
NAMES = list(ROBOT.joint_names)
STATUS = 'snake_sim: sim_node'


def go_to(pose, seconds: float) -> JointTrajectory:
    """One point, zero stamp: reach ``pose`` (rad) ``seconds`` after receipt."""
    point = JointTrajectoryPoint(positions=[float(v) for v in pose],
                                 time_from_start=Duration(sec=int(seconds),
                                                          nanosec=int(seconds % 1 * 1e9)))
    return JointTrajectory(joint_names=list(reversed(NAMES)), points=[point])


def sim_status(messages):
    """Key values and level of the newest sim status, or (None, None)."""
    for msg in reversed(messages):
        for status in msg.status:
            if status.name == STATUS:
                return {kv.key: kv.value for kv in status.values}, status.level
    return None, None


@pytest.fixture
def sim(launch_node):
    process = launch_node('snake_sim', 'sim_node', params={
        'command_timeout_s': 0.4, 'diagnostics_rate_hz': 5.0})
    process.wait_for_output(r'sim_node: 9 links', timeout=30)
    return process


@pytest.mark.slow
def test_follows_a_trajectory_then_holds_its_pose_when_input_stops(sim, ros_node):
    states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC)
    odometry = ros_node.collect(Odometry, interface.ODOM_TOPIC)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 10)
    assert ros_node.wait_for_match(publisher, 20)
    assert ros_node.spin_until(lambda: len(states) > 5, 20), 'no /joint_states'
    assert sim_status(diagnostics)[0] is not None or ros_node.spin_until(
        lambda: sim_status(diagnostics)[0] is not None, 10)
    assert sim_status(diagnostics)[0]['state'] == 'no_input'

    target = np.linspace(0.3, -0.3, len(NAMES))          # tail to head
    published = []

    def keep_commanding():
        publisher.publish(go_to(list(reversed(target)), 0.3))   # names are reversed too
        published.append(1)
        return False

    timer = ros_node.create_timer(0.1, keep_commanding)
    reached = ros_node.spin_until(
        lambda: np.max(np.abs(np.array(states[-1].position) - target)) < 0.02, 15)
    ros_node.destroy_timer(timer)
    assert reached, f'joints at {states[-1].position}, asked for {target}'

    latest = states[-1]
    assert list(latest.name) == NAMES
    assert len(latest.velocity) == len(latest.effort) == len(NAMES)
    stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in states]
    assert np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == pytest.approx(0.01, rel=1e-3)  # 100 Hz of sim time
    assert any(np.max(np.abs(s.effort)) > 0.01 for s in states), 'servos never pushed'
    assert odometry and odometry[-1].header.frame_id == interface.ODOM_FRAME
    assert odometry[-1].child_frame_id == interface.BASE_FRAME

    # No more input: stale after command_timeout_s, reported, pose held.
    assert ros_node.spin_until(lambda: (sim_status(diagnostics)[0] or {}).get('state')
                               == 'stale', 10), sim_status(diagnostics)
    values, level = sim_status(diagnostics)
    assert level == DiagnosticStatus.WARN and int(values['stale_events']) >= 1
    held = np.array(states[-1].position)
    count = len(states)
    assert ros_node.spin_until(lambda: len(states) > count + 30, 10)
    np.testing.assert_allclose(states[-1].position, held, atol=5e-3)
    np.testing.assert_allclose(held, target, atol=0.03)
    # Pace figures depend on the machine: only that they are measured and sane.
    assert 0.0 < float(values['real_time_factor']) and float(values['overruns']) >= 0
    assert 0.0 < float(values['physics_load']) <= 1.0


@pytest.mark.slow
def test_emergency_stop_latches_until_enable(sim, ros_node):
    states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 10)
    answer = ros_node.call(Trigger, '/sim_node/emergency_stop', Trigger.Request(), 20)
    assert answer.success and 'latched' in answer.message
    assert ros_node.spin_until(
        lambda: sim_status(diagnostics)[1] == DiagnosticStatus.ERROR, 10)
    assert sim_status(diagnostics)[0]['state'] == 'estop'

    assert ros_node.wait_for_match(publisher, 10)
    publisher.publish(go_to([0.5] * len(NAMES), 0.1))
    count = len(states)
    assert ros_node.spin_until(lambda: len(states) > count + 50, 10)
    assert np.max(np.abs(states[-1].position)) < 1e-3, 'moved while stopped'

    assert ros_node.call(SetBool, '/sim_node/enable', SetBool.Request(data=True)).success
    publisher.publish(go_to([0.5] * len(NAMES), 0.1))
    assert ros_node.spin_until(lambda: min(states[-1].position) > 0.4, 10), \
        states[-1].position


@pytest.mark.slow
def test_publishes_clock_faster_than_real_time(launch_node, ros_node):
    """/clock at the asked real-time factor 3 if the machine can: sim time advances in
    exact publish periods (never re-anchored or skipped), never faster than asked,
    and a shortfall is reported (WARN with the measured factor)."""
    process = launch_node('snake_sim', 'sim_node', params={
        'publish_clock': True, 'real_time_factor': 3.0, 'links': 4, 'publish_rate_hz': 50,
        'diagnostics_rate_hz': 2.0})
    process.wait_for_output(r'sim_node: 4 links .* publishing /clock', timeout=30)
    # Deep: a busy test process must not drop clock messages from its queue.
    clocks = ros_node.collect(Clock, '/clock', qos=1000)
    states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    def seconds(clock):
        return clock.clock.sec + clock.clock.nanosec * 1e-9

    assert ros_node.spin_until(lambda: len(clocks) > 10, 20)
    start, first, wall = len(clocks), seconds(clocks[-1]), time.monotonic()
    assert ros_node.spin_until(lambda: seconds(clocks[-1]) - first >= 3.0, 60), \
        'sim time did not advance 3 s within 60 s'
    rate = (seconds(clocks[-1]) - first) / (time.monotonic() - wall)
    steps = np.diff([seconds(c) for c in clocks[start - 1:]])
    np.testing.assert_allclose(steps, 1 / 50, atol=1e-9)    # one publish period each
    assert rate <= 3.0 * 1.1, f'/clock ran at {rate:.2f} x real time, asked 3'
    seen = len(diagnostics)
    assert ros_node.spin_until(lambda: len(diagnostics) > seen, 10)
    values, level = sim_status(diagnostics)
    assert float(values['real_time_factor_target']) == 3.0
    if float(values['real_time_factor']) < 0.9 * 3.0:
        assert level == DiagnosticStatus.WARN and 'is low' in diagnostics[-1].status[0].message
    assert len(states[-1].name) == 3
    assert states[-1].header.stamp.sec < 1000, 'with /clock the stamps are sim time from 0'


@pytest.mark.parametrize('params, message', [
    ({'publish_rate_hz': 300.0}, 'must divide'),
    ({'surface': 'ice'}, 'surfaces.ice'),
])
def test_bad_parameters_exit_with_code_2(launch_node, params, message):
    process = launch_node('snake_sim', 'sim_node', params=params)
    assert process.wait_exit(30) == 2
    assert message in process.output()


@pytest.mark.slow
def test_on_its_clock_the_sim_runs_no_further_than_two_stream_intervals_ahead(launch_node,
                                                                              ros_node):
    """Trajectories streamed at 50 Hz on the sim's /clock (0.5 s of points each, as the
    gait's), then none (a gait starved on a busy machine): sim time stops two intervals
    past the newest one instead of running on along its prediction, and goes on as soon
    as the next arrives. A gait's first moving trajectory, late by less than
    input_wait_s, so finds the body at most two intervals along the straight pose."""
    launch_node('snake_sim', 'sim_node', params={
        'publish_clock': True, 'use_sim_time': True, 'input_wait_s': 30.0,
        'diagnostics_rate_hz': 10.0})
    clocks = ros_node.collect(Clock, '/clock', qos=1000)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 10)
    assert ros_node.wait_for_match(publisher, 20)
    assert ros_node.spin_until(lambda: clocks and sim_status(diagnostics)[0] is not None, 30)

    def now_s():
        return clocks[-1].clock.sec + clocks[-1].clock.nanosec * 1e-9

    def straight_from(start_s):
        msg = JointTrajectory(joint_names=NAMES, points=[
            JointTrajectoryPoint(positions=[0.0] * len(NAMES), velocities=[0.0] * len(NAMES),
                                 time_from_start=Duration(nanosec=20_000_000 * k))
            for k in range(26)])
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(start_s), round(start_s % 1 * 1e9)
        return msg

    newest = None          # s, the newest start sent: every 20 ms of sim time, as a gait
    for _ in range(50):
        due = np.floor(now_s() / 0.02 + 1e-9) * 0.02
        newest = due if newest is None else max(due, newest + 0.02)
        publisher.publish(straight_from(newest))
        ros_node.spin_until(lambda due_s=newest + 0.02: now_s() > due_s - 1e-9, 10)
    waits = int(sim_status(diagnostics)[0]['input_waits'])
    # The sender falls silent: the sim waits, at two intervals past the newest start
    # (its status, one per sim instant, says when: sim_time_s, to 10 ms).
    assert ros_node.spin_until(
        lambda: int(sim_status(diagnostics)[0]['input_waits']) > waits, 30), (
        sim_status(diagnostics), now_s(), newest)
    waiting_at = float(sim_status(diagnostics)[0]['sim_time_s'])
    # Two intervals past the newest's start; without the stream horizon, 0.5 s along it.
    assert newest < waiting_at <= newest + 2 * 0.02 + 0.005, (waiting_at, newest)
    seen = len(clocks)
    # The next trajectory lets it go on.
    publisher.publish(straight_from(newest + 0.02))
    assert ros_node.spin_until(lambda: now_s() > newest + 0.05, 30), (now_s(), newest)
    assert len(clocks) > seen
