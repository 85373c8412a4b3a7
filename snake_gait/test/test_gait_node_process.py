"""gait_node as a separate process, observed by a subscriber in the test process.

The node is started from the installed executable (what ``ros2 run snake_gait
gait_node`` runs). Amplitude, phase lag and frequency are fitted from the
received samples, not read back from parameters.
"""
import math

import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description

pytestmark = pytest.mark.slow

ALPHA, BETA, OMEGA = 0.5, 0.6, 3.0


def samples(messages, first_point_only=False):
    """(t s, q rad (T, n)) from all points of the messages, sorted by time."""
    rows = []
    for msg in messages:
        t0 = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        points = msg.points[:1] if first_point_only else msg.points
        for p in points:
            rows.append((t0 + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                         *p.positions))
    data = np.array(sorted(rows))
    return data[:, 0], data[:, 1:]


def fit_sinusoid(t, y):
    """(amplitude, omega, phase, offset) of y ~ A sin(w t + p) + c, w by grid then LSQ."""
    t = t - t[0]

    def linear_fit(w):
        basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
        coef, residual, *_ = np.linalg.lstsq(basis, y, rcond=None)
        return coef, float(np.sum((basis @ coef - y) ** 2))

    grid = np.linspace(0.5, 8.0, 751)
    w = grid[np.argmin([linear_fit(w)[1] for w in grid])]
    for step in (0.005, 0.0005):   # refine around the best grid point
        local = np.linspace(w - 10 * step, w + 10 * step, 21)
        w = local[np.argmin([linear_fit(x)[1] for x in local])]
    (s, c, offset), _ = linear_fit(w)
    return math.hypot(s, c), w, math.atan2(c, s), offset


def wrap(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def set_parameters(ros_node, **values):
    request = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    return ros_node.call(SetParameters, '/gait_node/set_parameters', request).results


@pytest.fixture
def gait(launch_node, ros_node):
    process = launch_node('snake_gait', 'gait_node', params=dict(
        alpha=ALPHA, beta=BETA, omega=OMEGA, ramp_time_s=0.2, rate_hz=50.0))
    received = ros_node.collect(JointTrajectory, interface.TRAJECTORY_TOPIC)
    assert ros_node.spin_until(lambda: len(received) > 0, timeout=20.0), process.output()
    return process, received


def test_publishes_the_serpenoid(gait, ros_node):
    process, received = gait
    desc = load_description()
    start = len(received)
    assert ros_node.spin_until(lambda: len(received) >= start + 150, timeout=15.0)
    messages = received[start + 25:]          # past the 0.2 s ramp
    assert all(list(m.joint_names) == list(desc.joint_names) for m in messages)
    assert all(len(m.points) == 11 and len(m.points[0].velocities) == desc.n_joints
               for m in messages)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in messages])
    assert 1.0 / np.median(np.diff(stamps)) == pytest.approx(50.0, rel=0.1)

    t, q = samples(messages)
    fits = [fit_sinusoid(t, q[:, i]) for i in range(desc.n_joints)]
    for amplitude, omega, _, offset in fits:
        assert amplitude == pytest.approx(2 * ALPHA, rel=0.02)
        assert omega == pytest.approx(OMEGA, rel=0.01)
        assert offset == pytest.approx(0.0, abs=0.02)
    lags = [wrap(fits[i + 1][2] - fits[i][2]) for i in range(desc.n_joints - 1)]
    np.testing.assert_allclose(lags, BETA, atol=0.02)


def test_runtime_change_takes_effect_without_a_jump(gait, ros_node):
    process, received = gait
    assert ros_node.spin_until(lambda: len(received) >= 30, timeout=10.0)
    before = len(received)
    results = set_parameters(ros_node, omega=1.5, alpha=0.3)
    assert all(r.successful for r in results), [r.reason for r in results]
    # alpha slews at 0.5 rad/s: 0.4 s to go from 0.5 to 0.3; omega at 2 rad/s^2.
    assert ros_node.spin_until(lambda: len(received) >= before + 250, timeout=15.0)
    t, q = samples(received[before - 10:], first_point_only=True)
    dt = np.diff(t)
    rate = np.abs(np.diff(q, axis=0)) / dt[:, None]
    # The wave's own speed 2*alpha*omega = 3 rad/s plus the slews; a phase reset
    # or a step in alpha would give tens of rad/s between 20 ms samples.
    assert rate.max() < 2 * ALPHA * OMEGA + 2.0
    late_t, late_q = samples(received[before + 100:])
    amplitude, omega, _, _ = fit_sinusoid(late_t, late_q[:, 0])
    assert omega == pytest.approx(1.5, rel=0.02)
    assert amplitude == pytest.approx(0.6, rel=0.03)


def test_bad_parameters_rejected_and_gait_keeps_running(gait, ros_node):
    process, received = gait
    for bad in (dict(alpha=math.nan), dict(omega=50.0), dict(rate_hz=-1.0),
                dict(alpha=0.9)):
        (result,) = set_parameters(ros_node, **bad)
        assert not result.successful and result.reason, bad
    count = len(received)
    assert ros_node.spin_until(lambda: len(received) >= count + 20, timeout=5.0)
    t, q = samples(received[count:])
    assert np.abs(q).max() <= 2 * ALPHA + 1e-9


def test_enable_service_stops_to_straight(gait, ros_node):
    process, received = gait
    response = ros_node.call(SetBool, '/gait_node/enable', SetBool.Request(data=False))
    assert response.success
    # The stop ramp is 0.2 s; then every point is straight.
    assert ros_node.spin_until(
        lambda: np.allclose(received[-1].points[-1].positions, 0.0, atol=1e-9), timeout=5.0)
    assert process.stop() == 0


def test_cmd_vel_steers_and_stale_command_stops_the_wave(gait, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist

    process, received = gait
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)

    def latest(key):
        for array in reversed(diagnostics):
            for status in array.status:
                if status.name == 'snake_gait: gait_node':
                    values = {kv.key: kv.value for kv in status.values}
                    return values[key]
        return None

    publisher = ros_node.create_publisher(Twist, interface.CMD_VEL_TOPIC, 1)
    assert ros_node.wait_for_match(publisher, timeout=10.0)
    desc = load_description()
    speed = 0.5 * OMEGA * desc.gait.speed_per_omega        # half the current speed
    command = Twist()
    command.linear.x = speed
    timer = ros_node.create_timer(0.05, lambda: publisher.publish(command))
    assert ros_node.spin_until(lambda: latest('cmd_vel_active') == 'True'
                               and float(latest('omega')) == pytest.approx(OMEGA / 2),
                               timeout=10.0), diagnostics[-1:]
    ros_node.destroy_timer(timer)
    # No more commands: after cmd_vel_timeout_s the wave slews to omega = 0.
    assert ros_node.spin_until(lambda: latest('cmd_vel_active') == 'False'
                               and float(latest('omega')) == 0.0, timeout=10.0)
    assert 'stopping the wave' in process.output()


def test_on_sim_time_an_enabled_gait_starts_its_ramp_when_the_clock_starts(launch_node,
                                                                          ros_node):
    """Enabled before any /clock (a sim whose clock the gait has not matched yet, as on a
    busy machine): the gait's time starts at its first tick, so its first trajectory is
    the ramp's start from straight, not the whole ramp taken in one step."""
    from rosgraph_msgs.msg import Clock
    process = launch_node('snake_gait', 'gait_node', params={
        'use_sim_time': True, 'autostart': False, 'alpha': 0.7, 'omega': 3.0})
    process.wait_for_output(r'waiting for ~/enable', timeout=30)
    trajectories = ros_node.collect(JointTrajectory, interface.TRAJECTORY_TOPIC, 50)
    clock_pub = ros_node.create_publisher(Clock, '/clock', 10)
    assert ros_node.call(SetBool, '/gait_node/enable', SetBool.Request(data=True)).success
    assert ros_node.wait_for_match(clock_pub, 20)
    start_ns = 5 * 10**9                       # the sim's clock has run 5 s already

    def tick_clock(k):
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(start_ns + k * 10_000_000, 10**9)
        clock_pub.publish(clock)
    for k in range(3000):                      # 10 ms of sim time a step until one comes
        tick_clock(k)
        if ros_node.spin_until(lambda: bool(trajectories), 0.01):
            break
    assert trajectories, 'no trajectory on the clock'
    first = np.array(trajectories[0].points[0].positions)
    stamp = trajectories[0].header.stamp.sec + trajectories[0].header.stamp.nanosec * 1e-9
    assert stamp >= start_ns * 1e-9
    assert np.abs(first).max() < 0.05, first        # straight: the ramp just began
