"""``ros2 launch snake_bringup sim.launch.py [surface:=NAME] [friction:=viscous|coulomb]
[real_time_factor:=X] [record:=true] [bag:=DIR]``

The simulated snake: sim_node (snake_sim), gait_node and energy_monitor
(snake_gait), optionally the bag recorder; the processes of
``snake_bringup.stacks.STACKS['sim']``, as ``make demo`` starts them.  The sim
publishes ``/clock`` and every node runs with ``use_sim_time``: a machine too
slow for real time runs the stack slower, with the same physics.
"""
import runpy
from pathlib import Path

_shared = runpy.run_path(str(Path(__file__).with_name('stack.launch.py')))


def generate_launch_description():
    return _shared['describe_stack']('sim')
