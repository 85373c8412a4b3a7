"""What a vcan test's own ROS node sees of a running stack: the joint states, the latest
diagnostics status per name, and waits on conditions with the stack's log tails in
the failure message (shared by test_vcan_stack.py and test_vcan_hardware_launch.py)."""
from __future__ import annotations

from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from snake_description import interface


class StackProbe:
    """ros_node: the root conftest's test node; log_tails: () -> the nodes' last output
    lines; check_alive: called on every wait poll, raises if the stack ended."""

    def __init__(self, ros_node, log_tails: Callable[[], str], wait_s: float,
                 check_alive: Callable[[str], None] = lambda what: None):
        self.node = ros_node
        self._log_tails = log_tails
        self._wait_s = wait_s
        self._check_alive = check_alive
        self.joint_states = ros_node.collect(JointState, interface.JOINT_STATES_TOPIC,
                                             qos=qos_profile_sensor_data)
        self.statuses: dict[str, DiagnosticStatus] = {}
        ros_node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
                                     self._on_diagnostics, 50)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.statuses.update({s.name: s for s in msg.status})

    def values(self, name: str) -> dict:
        return {kv.key: kv.value for kv in self.statuses[name].values}

    def wait(self, predicate, what: str, timeout: float | None = None) -> None:
        timeout = self._wait_s if timeout is None else timeout

        def holds():
            self._check_alive(what)
            try:
                return predicate()
            except KeyError:     # a status not received yet
                return False
        assert self.node.spin_until(holds, timeout), \
            f'{what} (within {timeout} s){self._log_tails()}'

    def wait_for_new_diagnostics(self, name: str) -> None:
        """Forget ``name`` and wait until it is published again."""
        self.statuses.pop(name, None)
        self.wait(lambda: name in self.statuses, f'a new {name!r}')
