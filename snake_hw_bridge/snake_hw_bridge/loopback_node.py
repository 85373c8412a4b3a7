"""``ros2 run snake_hw_bridge bridge_loopback``: bridge_node and module_emulator in one
process on a python-can ``virtual`` bus: the hardware stack without hardware or vcan.

Both nodes keep their names, topics, services and parameters; ``interface`` is
forced to ``virtual`` and both use the same ``channel``.
"""
from __future__ import annotations

from rclpy.parameter import Parameter

from snake_description.node_runner import run_node

from .bridge_node import BridgeNode
from .core.canbus import BusOpenError
from .emulator_node import EmulatorNode

LOOPBACK_CHANNEL = 'snake_loopback'


def main(args=None) -> int:
    forced = [Parameter('interface', value='virtual'), Parameter('channel', value=LOOPBACK_CHANNEL)]
    # The emulator first, so that it hears the bridge's first heartbeat.
    return run_node(lambda: EmulatorNode(parameter_overrides=forced),
                    lambda: BridgeNode(parameter_overrides=forced),
                    program='bridge_loopback', args=args, start_failures=(BusOpenError,))


if __name__ == '__main__':
    raise SystemExit(main())
