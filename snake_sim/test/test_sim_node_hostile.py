"""Hostile trajectories to a sim_node process: refused like the bridge refuses them, or
limited like the bridge limits its setpoints (snake_description.trajectory_rules).

The reference is held inside ``joints.position_limit`` and each sample moves at most
``velocity_limit`` x its time step; past the limit the mechanical stop (a contact
spring-damper in the dynamics, description ``joints.stop_stiffness``) holds the joint.
What is left is how far the stop gives, ``STOP_MARGIN_RAD``. Measured: 0.028-0.031 rad
past it when every joint is thrown from -3 to +3 rad at once (the coiling body drives
the torque-saturated servos into their stops); 0.19 rad without the stop, and the old
sim reached 4.55 rad with 1e6 rad/s velocities. Waits are on
conditions (message counts, diagnostics) with deadlines, never on time.
"""
import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.description import load_description

ROBOT = load_description()
NAMES = list(ROBOT.joint_names)
LIMIT = ROBOT.limits.position
VELOCITY_LIMIT = ROBOT.limits.velocity
STATUS = 'snake_sim: sim_node'
# rad past the stop /joint_states may show (measured 0.031, see the module doc).
STOP_MARGIN_RAD = 0.05
# The joints follow a reference ramp at the velocity limit with the servo's lag: a
# joint may briefly exceed it by this fraction while it catches up.
SPEED_MARGIN = 0.15


def trajectory(times, positions, velocities=None) -> JointTrajectory:
    """Zero stamp (start on receipt); every joint at each point's value."""
    points = []
    for k, t in enumerate(times):
        point = JointTrajectoryPoint(positions=[float(positions[k])] * len(NAMES),
                                     time_from_start=Duration(sec=int(t),
                                                              nanosec=int(round(t % 1 * 1e9))))
        if velocities is not None:
            point.velocities = [float(velocities[k])] * len(NAMES)
        points.append(point)
    return JointTrajectory(joint_names=NAMES, points=points)


def sim_values(messages) -> dict:
    for msg in reversed(messages):
        for status in msg.status:
            if status.name == STATUS:
                return {kv.key: kv.value for kv in status.values}
    return {}


@pytest.fixture
def rig(launch_node, ros_node):
    process = launch_node('snake_sim', 'sim_node', params={
        'command_timeout_s': 2.5, 'diagnostics_rate_hz': 10.0})
    process.wait_for_output(r'sim_node: 9 links', timeout=30)
    states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC, 100)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 10)
    assert ros_node.wait_for_match(publisher, 20)
    assert ros_node.spin_until(lambda: len(states) > 5 and sim_values(diagnostics), 20)
    return ros_node, publisher, states, diagnostics


def spin_states(node, states, count):
    """Spin until ``count`` more /joint_states arrived (simulated 10 ms each)."""
    start = len(states)
    assert node.spin_until(lambda: len(states) >= start + count, 30), 'no /joint_states'
    return states[start:]


def positions(states):
    return np.array([s.position for s in states])


@pytest.mark.slow
def test_huge_velocities_and_references_beyond_the_stop_stay_at_the_stop(rig):
    node, publisher, states, diagnostics = rig
    # The case: positions 0.5 with 1e6 rad/s (the old Hermite reached 4.55 rad).
    publisher.publish(trajectory([0.0, 0.05, 0.1, 0.15], [0.5, -0.5, 0.5, -0.5],
                                 [1e6, -1e6, 1e6, -1e6]))
    seen = spin_states(node, states, 40)
    # Then the stop: a jump from -3 rad to +3 rad and back, held past the limit.
    publisher.publish(trajectory([0.0, 1.0, 1.01, 2.0], [-3.0, -3.0, 3.0, 3.0]))
    seen += spin_states(node, states, 200)
    publisher.publish(trajectory([0.0, 0.5], [LIMIT, LIMIT], [VELOCITY_LIMIT, 0.0]))
    seen += spin_states(node, states, 80)
    q = positions(seen)
    print(f'max |q| {np.abs(q).max():.4f} rad, {np.abs(q).max() - LIMIT:+.4f} rad past the stop')
    assert np.abs(q).max() <= LIMIT + STOP_MARGIN_RAD, np.abs(q).max()
    assert q.max() > LIMIT - 0.05 and q.min() < -LIMIT + 0.05     # the stop was reached
    assert node.spin_until(lambda: int(float(sim_values(diagnostics).get(
        'limited_samples', 0))) > 0, 10), sim_values(diagnostics)


@pytest.mark.slow
@pytest.mark.parametrize('bad', [float('nan'), float('inf'), -float('inf')])
def test_non_finite_velocities_are_refused_with_the_bridges_reason(rig, bad):
    node, publisher, states, diagnostics = rig
    publisher.publish(trajectory([0.0, 0.2], [0.3, 0.3], [0.0, bad]))
    assert node.spin_until(lambda: int(sim_values(diagnostics).get(
        'trajectories_rejected', 0)) >= 1, 10), sim_values(diagnostics)
    values = sim_values(diagnostics)
    assert values['last_rejection'] == 'point 1: velocities not finite (NaN or inf)'
    assert int(values['trajectories_accepted']) == 0
    assert np.abs(positions(spin_states(node, states, 20))).max() < 1e-3   # never moved


@pytest.mark.slow
def test_resume_after_a_hold_ramps_at_the_velocity_limit(rig):
    node, publisher, states, diagnostics = rig
    publisher.publish(trajectory([0.0, 0.5], [0.0, 1.0]))
    assert node.spin_until(lambda: min(states[-1].position) > 0.98, 30), states[-1].position
    # Disabled: the pose held; enabled again, the old trajectory dropped.
    assert node.call(SetBool, '/sim_node/enable', SetBool.Request(data=False)).success
    assert node.spin_until(lambda: sim_values(diagnostics).get('state') == 'disabled', 10)
    assert node.call(SetBool, '/sim_node/enable', SetBool.Request(data=True)).success
    # Resume with a trajectory that starts 2 rad away (the old sim jumped to it).
    publisher.publish(trajectory([0.0, 0.5], [-1.0, -1.0]))
    seen = spin_states(node, states, 120)
    q = positions(seen)
    assert q[-1].max() < -0.95, q[-1]
    speed = np.abs(np.array([s.velocity for s in seen])).max()
    assert speed <= VELOCITY_LIMIT * (1.0 + SPEED_MARGIN), speed
    # The finite-difference speed too (the published velocity is the model's).
    stamps = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in seen])
    slope = np.abs(np.diff(q, axis=0) / np.diff(stamps)[:, None]).max()
    assert slope <= VELOCITY_LIMIT * (1.0 + SPEED_MARGIN), slope
