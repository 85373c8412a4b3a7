"""ROS-free core of snake_energy: the figures (:mod:`.figures`)."""
from .figures import *  # noqa: F401,F403
from .figures import __all__  # noqa: F401
