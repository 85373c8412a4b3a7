"""The ``main()`` body shared by this project's nodes: spin until Ctrl-C or SIGTERM.

SIGINT and SIGTERM only set a flag that the spin loop checks between
callbacks (at least every :data:`POLL_S`), so a node always stops between two
callbacks: rclpy's default handler would invalidate the context under a
callback that is still publishing, and an exception raised asynchronously can
land inside rclpy's C++ message conversion. A ``ValueError`` while building the
node (a bad parameter, a bad description) is printed as one line
``<program>: error: ...`` and gives exit code 2.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

POLL_S = 0.1


class _StopFlag:
    def __init__(self):
        self.raised = False

    def __call__(self, _signum, _frame):
        self.raised = True


def run_node(make_node: Callable[[], Node], program: str, args=None) -> int:
    """Build the node, spin it until a stop signal, destroy it; the process exit code."""
    stop = _StopFlag()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.raised:
            executor.spin_once(timeout_sec=POLL_S)
    except ExternalShutdownException:
        pass
    except ValueError as error:   # DescriptionError is a ValueError
        print(f'{program}: error: {error}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
