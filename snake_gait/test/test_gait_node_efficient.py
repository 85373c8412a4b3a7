"""gait_node in efficient mode: the gait map picks alpha, beta, omega for the target speed."""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist

from snake_description import interface
from snake_description.description import load_description
from snake_gait.core.gait_map import GaitMap

pytestmark = pytest.mark.slow


def expected(speed, surface='paper_efficient'):
    desc = load_description()
    return GaitMap.load().lookup(desc.surface(surface).ratio, speed,
                                 position_limit=desc.limits.position,
                                 max_omega=desc.gait.max_omega).gait


def gait_status(diagnostics) -> dict:
    """The gait node's newest /diagnostics values ({} before the first)."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name == 'snake_gait: gait_node':
                return {kv.key: kv.value for kv in status.values}
    return {}


def test_target_speed_then_cmd_vel_choose_the_gait(launch_node, ros_node):
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)

    def latest():
        return gait_status(diagnostics)

    def shows(gait, tolerance=2e-3):
        values = latest()
        return values and all(abs(float(values[k]) - getattr(gait, k)) < tolerance
                              for k in ('alpha', 'beta', 'omega'))

    process = launch_node('snake_gait', 'gait_node', params=dict(
        gait_mode='efficient', target_speed=0.03, surface='paper_efficient',
        amplitude_rate=50.0, omega_rate=50.0, ramp_time_s=0.2))
    slow = expected(0.03)
    assert ros_node.spin_until(lambda: shows(slow), timeout=20.0), (latest(), process.output())
    assert latest()['gait_mode'] == 'efficient'

    publisher = ros_node.create_publisher(Twist, interface.CMD_VEL_TOPIC, 1)
    assert ros_node.wait_for_match(publisher, timeout=10.0)
    command = Twist()
    command.linear.x = 0.06
    timer = ros_node.create_timer(0.05, lambda: publisher.publish(command))
    fast = expected(0.06)
    assert fast.omega > slow.omega
    assert ros_node.spin_until(lambda: shows(fast), timeout=10.0), latest()
    ros_node.destroy_timer(timer)
    # Stale /cmd_vel: back to the target_speed parameter, not to a stop.
    assert ros_node.spin_until(lambda: shows(slow), timeout=10.0), latest()
    assert 'back to target_speed' in process.output()


def test_a_ground_estimate_retargets_the_efficient_gait(launch_node, ros_node):
    """The terrain estimator's /terrain_estimator/friction (its layout, published here by
    the test) moves efficient mode to the map's gait for the estimated C_T/C_N; a
    message without the layout is ignored with a warning."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)

    def latest():
        return gait_status(diagnostics)

    def shows(gait, source):
        values = latest()
        return values and values['ground_source'] == source and all(
            abs(float(values[k]) - getattr(gait, k)) < 2e-3 for k in ('alpha', 'beta', 'omega'))

    process = launch_node('snake_gait', 'gait_node', params=dict(
        gait_mode='efficient', target_speed=0.1, surface='paper_efficient',
        amplitude_rate=50.0, omega_rate=50.0, ramp_time_s=0.2))
    assert ros_node.spin_until(lambda: shows(expected(0.1), 'surface paper_efficient'),
                               timeout=20.0), (latest(), process.output())
    publisher = ros_node.create_publisher(Float64MultiArray, interface.TERRAIN_FRICTION_TOPIC, 10)
    assert ros_node.wait_for_match(publisher, timeout=10.0)
    publisher.publish(Float64MultiArray(data=[1.0, 2.0, 0.0, 0.0, 1.0]))     # no layout
    low = load_description().surface('low_ratio')
    estimate = Float64MultiArray(data=[low.c_t, low.c_n, 0.01, 0.01, 0.995])
    estimate.layout.dim = [MultiArrayDimension(label=','.join(interface.TERRAIN_FRICTION_LAYOUT),
                                               size=5, stride=5)]
    timer = ros_node.create_timer(0.5, lambda: publisher.publish(estimate))
    assert ros_node.spin_until(lambda: shows(expected(0.1, 'low_ratio'), 'terrain_estimator'),
                               timeout=15.0), (latest(), process.output())
    ros_node.destroy_timer(timer)
    assert float(latest()['ground_ratio']) == pytest.approx(low.ratio)
    assert 'terrain estimate without the layout' in process.output()
    assert 'ground: C_T/C_N 0.01 from terrain_estimator' in process.output()


def test_unknown_surface_is_refused_at_start(launch_node):
    process = launch_node('snake_gait', 'gait_node', params=dict(gait_mode='efficient',
                                                                 surface='ice'))
    assert process.proc.wait(timeout=20.0) != 0
    assert 'ice' in process.output()
