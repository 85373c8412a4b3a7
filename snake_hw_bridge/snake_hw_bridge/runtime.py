"""What the bridge's nodes share: the core adapter and its event logging.

Their ``main()`` is :func:`snake_description.node_runner.run_node`, every node's.
"""
from __future__ import annotations

from rclpy.node import Node

from .core.diagnostics import Level


def log_events(logger, events) -> None:
    """Log and remove the core's queued (Level, text) events."""
    while events:
        level, text = events.popleft()
        # One call site per severity: rclpy refuses a call site that changes severity.
        if level is Level.ERROR:
            logger.error(text)
        elif level is Level.OK:
            logger.info(text)
        else:
            logger.warning(text)


class CoreNode(Node):
    """A node that adapts one core object: ``self.core`` has ``events`` and ``close()``."""

    core = None

    def now_s(self) -> float:
        """s, the node clock."""
        return self.get_clock().now().nanoseconds * 1e-9

    def log_core_events(self) -> None:
        log_events(self.get_logger(), self.core.events)

    def destroy_node(self):
        if self.core is not None:
            self.core.close()        # the bridge's close sends its safe stop first
            self.log_core_events()
        return super().destroy_node()
