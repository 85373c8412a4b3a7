"""``ros2 launch snake_bringup hardware.launch.py [channel:=can0] [interface:=socketcan]
[record:=true] [bag:=DIR]``

The real snake on its CAN bus: bridge_node (snake_hw_bridge), gait_node and
energy_monitor (snake_gait), optionally the bag recorder; the processes of
``snake_bringup.stacks.STACKS['hardware']``.  Bring the bus up first with
``tools/can_up.sh can0``; the gait waits for ``/gait_node/enable``.
"""
import runpy
from pathlib import Path

_shared = runpy.run_path(str(Path(__file__).with_name('stack.launch.py')))


def generate_launch_description():
    return _shared['describe_stack']('hardware')
