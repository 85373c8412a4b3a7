"""What the executables share: ``main()`` (init, build, spin, clean shutdown), event logging."""
from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from .core.canbus import BusOpenError
from .core.diagnostics import Level


def run(*node_factories, args=None) -> int:
    """Spin the nodes the factories build (one executor, one thread) until Ctrl-C.

    A bad parameter or a bus that cannot be opened ends the process with exit
    code 1 and the reason on stderr; Ctrl-C, SIGTERM and external shutdown exit with 0.
    """
    rclpy.init(args=args)
    nodes = []
    try:
        try:
            for factory in node_factories:
                nodes.append(factory())
        except (BusOpenError, ValueError, TypeError) as exc:
            print(f'{sys.argv[0].rsplit("/", 1)[-1]}: {exc}', file=sys.stderr, flush=True)
            return 1
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGTERM shuts the context down under a running callback, whose publish then
        # fails: that is a normal stop, anything else is not.
        if rclpy.ok():
            raise
    finally:
        for node in reversed(nodes):
            try:
                node.destroy_node()
            except KeyboardInterrupt:    # a second Ctrl-C while shutting down
                pass
        rclpy.try_shutdown()
    return 0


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
