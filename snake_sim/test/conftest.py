"""Fixtures of the snake_sim tests (the stack-wide ones are in the root conftest.py)."""
from __future__ import annotations

import dataclasses

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from snake_description.interface import JOINT_STATES_TOPIC

# Deep and reliable: every message published in a test must reach the recorder.
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE)


@dataclasses.dataclass
class Recording:
    publisher: object      # this test's reliable /joint_states publisher
    recorder: object       # the installed ``record`` (root conftest NodeProcess)
    qos: QoSProfile        # the publisher's QoS, for more publishers of the test

    def publish_numbered(self, k: int, joint_names, stamp) -> None:
        """A /joint_states message whose first position is ``k`` (to find gaps, order)."""
        n = len(joint_names)
        msg = JointState(name=list(joint_names), position=[float(k)] + [0.0] * (n - 1),
                         velocity=[0.0] * n, effort=[0.0] * n)
        msg.header.stamp = stamp
        self.publisher.publish(msg)


@pytest.fixture
def start_recording(ros_node, launch_node):
    """Factory: ``start_recording(bag_path, *record_args, ready=regex)`` runs the installed
    ``record --output bag_path *record_args``, waits for its ``ready`` line and for
    its subscription to match this test's /joint_states publisher: a Recording."""
    def start(bag_path, *record_args: str,
              ready: str = rf'recording {JOINT_STATES_TOPIC} ') -> Recording:
        publisher = ros_node.create_publisher(JointState, JOINT_STATES_TOPIC, RELIABLE)
        recorder = launch_node('snake_sim', 'record', '--output', str(bag_path), *record_args)
        recorder.wait_for_output(ready, timeout=30)
        assert ros_node.wait_for_match(publisher, 10)
        return Recording(publisher, recorder, RELIABLE)
    return start

