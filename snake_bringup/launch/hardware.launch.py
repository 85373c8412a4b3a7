"""``ros2 launch snake_bringup hardware.launch.py [channel:=can0] [interface:=socketcan]
[emulator:=true] [loopback:=true] [record:=true] [bag:=DIR]``

The real snake on its CAN bus: bridge_node (snake_hw_bridge), gait_node and
energy_monitor (snake_gait), optionally the bag recorder; the processes of
``snake_bringup.stacks.STACKS['hardware']``.  Bring the bus up first with
``tools/can_up.sh can0``; the operator enables ``/bridge_node/enable``, then
``/gait_node/enable``.  Without the robot: ``emulator:=true channel:=vcan0``
adds module_emulator on a vcan channel; ``loopback:=true`` runs the bridge and
the emulated modules in one process on a python-can virtual bus (no CAN at
all).  ``interface:=virtual`` alone is refused (a virtual bus exists only
inside one process).  When the bridge exits, the whole stack ends.
"""
import runpy
from pathlib import Path

_shared = runpy.run_path(str(Path(__file__).with_name('stack.launch.py')))


def generate_launch_description():
    return _shared['describe_stack']('hardware')
