"""ROS-free dynamics core of the planar snake: NumPy/SciPy only, importable without rclpy.

See docs/dynamics.md. The sim node steps :class:`SnakeStepper`; studies call
:func:`rollout_batch`; the ``simulate`` CLI calls :func:`simulate`.
"""
from .friction import FRICTION_KINDS, FrictionModel  # noqa: F401
from .model import SnakeModel  # noqa: F401
from .rollout import RolloutResult, rollout_batch, simulate  # noqa: F401
from .servo import ServoModel  # noqa: F401
from .stepper import SnakeState, SnakeStepper  # noqa: F401
