"""The nine-module snake's single source of truth: geometry, masses, limits,
servo gains, CAN ids, surfaces, the shared ROS interface names, the URDF."""
from .description import (  # noqa: F401
    DEFAULT_DESCRIPTION_PATH,
    CanSpec,
    DescriptionError,
    GaitDefaults,
    JointLimits,
    LinkSpec,
    ServoGains,
    SnakeDescription,
    Surface,
    box_inertia,
    description_path,
    load_description,
    parse_description,
)
