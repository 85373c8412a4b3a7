"""/cmd_vel warnings are throttled (issue 12, item 7): a publisher of non-finite
commands repeats at its rate, the log must not. The gait node's commander
(snake_gait.core.commander) rate-limits them; here, the node logs what it gets."""
import math

import pytest
import rclpy
from geometry_msgs.msg import Twist

from snake_gait.gait_node import GaitNode


class RecordingLogger:
    """Stands in for the node's logger: every warning call with its keyword arguments."""

    def __init__(self):
        self.warnings = []

    def warning(self, text, **kwargs):
        self.warnings.append((text, kwargs))

    warn = warning

    def __getattr__(self, name):
        return lambda *args, **kwargs: None


@pytest.fixture
def node(ros_env):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    gait = GaitNode(context=context)
    yield gait
    gait.destroy_node()
    rclpy.shutdown(context=context)


@pytest.mark.parametrize('mode, linear, angular', [
    ('manual', math.nan, 0.0), ('manual', 0.1, math.inf), ('efficient', math.nan, 0.0),
    ('efficient', -math.inf, 0.0)])
def test_non_finite_cmd_vel_warnings_are_throttled(node, monkeypatch, mode, linear, angular):
    node.set_parameters([rclpy.parameter.Parameter('gait_mode', value=mode)])
    assert node.settings.gait_mode == mode
    logger = RecordingLogger()
    monkeypatch.setattr(node, 'get_logger', lambda: logger)
    msg = Twist()
    msg.linear.x, msg.angular.z = linear, angular
    for _ in range(50):
        node._on_cmd_vel(msg)
    ignored = [text for text, _ in logger.warnings if text.startswith('/cmd_vel ignored')]
    # 50 within far less than CMD_VEL_IGNORED_REPEAT_S (1 s) of node time: one line.
    assert len(ignored) == 1, logger.warnings
    assert 'non-finite' in ignored[0] or 'must be finite' in ignored[0]
    assert not node.commander.cmd_vel_active      # an ignored command takes no control
