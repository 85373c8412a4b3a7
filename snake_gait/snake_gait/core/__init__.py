"""ROS-free gait core: NumPy only, importable without rclpy."""
from .ramps import GaitGenerator, GaitSample, GaitState, stream_first_points  # noqa: F401
from .serpenoid import (  # noqa: F401
    PAPER_EFFICIENT_GAIT,
    PAPER_FIG3_GAIT,
    SerpenoidParams,
    joint_phase_offsets,
    serpenoid,
    serpenoid_at_phase,
)
from .steering import LinearSteering  # noqa: F401
