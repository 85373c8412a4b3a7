"""The installed executables as separate processes (root conftest fixtures).

python-can's virtual bus does not cross processes, so here bridge_node runs alone
on one (all modules stale), and bridge_loopback runs bridge_node and
module_emulator in one process; the two-process test over vcan0 is the vcan set's.
"""
import math
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from snake_description import interface
from snake_description.description import load_description

DESCRIPTION = load_description()
NODES = DESCRIPTION.can.node_ids


def statuses(messages):
    return {s.name: s for m in messages for s in m.status}


def trajectory(q, names=DESCRIPTION.joint_names):
    msg = JointTrajectory()
    msg.joint_names = list(names)
    for t in (0.0, 5.0):
        point = JointTrajectoryPoint(positions=list(q))
        point.time_from_start.sec = int(t)
        msg.points.append(point)
    return msg


def set_parameters(ros_node, node: str, parameters=(), **values):
    """SetParametersAtomically on ``node``: the one result (all set, or none)."""
    parameters = list(parameters) + [Parameter(k, value=v) for k, v in values.items()]
    request = SetParametersAtomically.Request(
        parameters=[p.to_parameter_msg() for p in parameters])
    return ros_node.call(SetParametersAtomically, f'{node}/set_parameters_atomically',
                         request).result


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['sigint', 'sigterm'])
def test_bridge_node_alone_reports_stale_modules_and_stops_cleanly(launch_node, ros_node,
                                                                    stop_signal):
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    bridge = launch_node('snake_hw_bridge', 'bridge_node',
                         params={'interface': 'virtual', 'channel': 'nobody_else'})
    wanted = [f'bridge_node: module {n} ' for n in NODES]
    assert ros_node.spin_until(lambda: all(any(k.startswith(w) for k in statuses(diagnostics))
                                           for w in wanted), 20.0), bridge.output()
    found = statuses(diagnostics)
    assert found['bridge_node: bridge'].message == 'disabled: startup'
    assert all(s.level == DiagnosticStatus.STALE for k, s in found.items() if ': module' in k)
    assert dict((kv.key, kv.value) for kv in found['bridge_node: can bus'].values)[
        'interface'] == 'virtual'
    assert bridge.stop(stop_signal) == 0
    assert 'Traceback' not in bridge.output()


# A bad parameter exits 2, a bus that cannot be opened 1 (snake_description.node_runner).
@pytest.mark.parametrize('executable, params, reason, code', [
    ('bridge_node', {'interface': 'bogus'}, 'interface must be one of socketcan, virtual', 2),
    ('bridge_node', {'interface': 'socketcan', 'channel': 'nosuchcan7'},
     "cannot open socketcan channel 'nosuchcan7'", 1),
    ('bridge_node', {'interface': 'virtual', 'command_timeout_s': 3.0, 'disable_timeout_s': 2.0},
     'disable_timeout_s', 2),
    ('module_emulator', {'interface': 'virtual', 'fault_code': 'MELTED'},
     'fault_code must be one of', 2),
    ('module_emulator', {'interface': 'virtual', 'silent_modules': [42]}, 'unknown node ids [42]',
     2),
    ('module_emulator', {'interface': 'virtual', 'delayed_modules': ['x']},
     'delayed_modules must be a list of CAN node ids', 2),
], ids=['interface', 'missing-channel', 'timeouts', 'fault-code', 'fault-node', 'fault-type'])
def test_bad_configuration_exits_with_the_reason(launch_node, executable, params, reason, code):
    process = launch_node('snake_hw_bridge', executable, params=params)
    assert process.wait_exit(20.0) == code, process.output()
    assert reason in process.output() and 'Traceback' not in process.output()


@pytest.mark.slow
def test_loopback_stack_end_to_end(launch_node, ros_node):
    joint_states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC,
                                    qos=qos_profile_sensor_data)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    # Watchdogs widened: this machine's cores are shared, the test is about the wiring.
    stack = launch_node('snake_hw_bridge', 'bridge_loopback', params={
        'feedback_timeout_cycles': 200, 'status_timeout_s': 5.0, 'watchdog_timeout_s': 2.0})
    stack.wait_for_output(r'module 9 \(head\) reporting', 20.0)
    assert ros_node.spin_until(lambda: len(joint_states) > 5, 10.0), stack.output()
    last = joint_states[-1]
    assert list(last.name) == list(DESCRIPTION.joint_names)
    assert len(last.effort) == DESCRIPTION.n_joints and all(math.isfinite(x) for x in last.position)
    assert ros_node.spin_until(lambda: any(k.startswith('module_emulator: module 9')
                                           for k in statuses(diagnostics)), 10.0)

    publisher = ros_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 1)
    assert ros_node.wait_for_match(publisher, 10.0)
    publisher.publish(trajectory([math.nan] * DESCRIPTION.n_joints))
    stack.wait_for_output(r'trajectory rejected, nothing sent: point 0: positions not finite', 10.0)
    publisher.publish(trajectory([0.2] * DESCRIPTION.n_joints))
    stack.wait_for_output(r'enabled: enabled by the first trajectory', 10.0)
    stack.wait_for_output(r'module 8 enabled', 10.0)
    assert ros_node.spin_until(lambda: abs(joint_states[-1].position[0] - 0.2) < 0.01, 10.0)

    # Parameters at run time: a bad value is refused with the reason; a fault injected
    # into the emulator shows up in the bridge.
    result = set_parameters(ros_node, '/bridge_node', command_timeout_s=5.0)
    assert not result.successful and 'disable_timeout_s' in result.reason
    assert set_parameters(ros_node, '/module_emulator', silent_modules=[3]).successful
    stack.wait_for_output(r'module 3 \(joint_3\) stale', 10.0)
    stack.wait_for_output(r'fault: module 3 \(joint_3\) stale', 10.0)
    assert set_parameters(ros_node, '/module_emulator', silent_modules=[2, 3],
                          faulted_modules=[5]).successful
    stack.wait_for_output(r'module 5 fault OVERCURRENT', 10.0)
    # An empty list, as `ros2 param set ... "[]"` sends it (a bool array).
    none = [Parameter(name, Parameter.Type.BOOL_ARRAY, []) for name in
            ('silent_modules', 'faulted_modules')]
    assert set_parameters(ros_node, '/module_emulator', parameters=none).successful
    stack.wait_for_output(r'module 5 fault cleared', 10.0)
    # The bridge learns it from module 5's next STATUS frame: wait for its status to be OK
    # (an enable before that is refused, rightly, with the fault as the reason).
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)

    def module_5_level():
        for array in reversed(diagnostics):
            for status in array.status:
                if status.name == 'bridge_node: module 5 (joint_5)':
                    return status.level
        return None
    assert ros_node.spin_until(lambda: module_5_level() == DiagnosticStatus.OK, 15.0)
    stack.wait_for_output(r'(?s)joint_3\) stale.*module 3 \(joint_3\) reporting', 10.0)

    response = ros_node.call(Trigger, '/bridge_node/emergency_stop', Trigger.Request())
    assert response.success
    for n in NODES:
        stack.wait_for_output(rf'module {n} e-stop', 10.0)
    response = ros_node.call(SetBool, '/bridge_node/enable', SetBool.Request(data=True))
    assert response.success, response.message
    stack.wait_for_output(r'enabled: enabled by operator', 10.0)
    stack.wait_for_output(r'(?s)module 8 enabled.*module 8 e-stop.*module 8 enabled', 10.0)
    assert stack.stop(signal.SIGINT) == 0
    assert 'Traceback' not in stack.output()
