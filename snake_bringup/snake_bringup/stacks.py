"""The one list of nodes per stack, shared by the launch files and the starter.

``launch/sim.launch.py`` and ``launch/hardware.launch.py`` (for ``ros2 launch``)
and ``snake_bringup.starter`` (for pip-only machines, ``make demo``) all build
their processes from :data:`STACKS`, so the three cannot drift.  This module
imports neither ``launch`` nor ``rclpy``: the starter runs where ``launch`` is
not installable.

Parameter files live in ``snake_bringup/config/`` and are installed to
``share/snake_bringup/config/``; each is a ROS 2 parameter file whose top-level
key is the node name of its :class:`NodeSpec`.  A node may take several files,
later ones overriding earlier ones (rcl's rule for repeated ``--params-file``):
the hardware stack layers ``gait_hardware.yaml`` over ``gait.yaml``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

CONFIG_PACKAGE = 'snake_bringup'


@dataclass(frozen=True)
class NodeSpec:
    """One process of a stack.

    ``package``/``executable`` name the console script installed to
    ``lib/<package>/<executable>``; ``name`` is the ROS node name it runs
    under (``__node`` remap); ``parameter_files`` are basenames in
    ``share/snake_bringup/config/``, applied in order (empty: node defaults).
    """

    package: str
    executable: str
    name: str
    parameter_files: tuple[str, ...] = ()


GAIT = NodeSpec('snake_gait', 'gait_node', 'gait_node', ('gait.yaml',))
# On the robot the gait waits for ``/gait_node/enable`` so the operator enables
# the modules first, with the body straight (see docs/on_the_robot.md).
GAIT_HARDWARE = NodeSpec('snake_gait', 'gait_node', 'gait_node',
                         ('gait.yaml', 'gait_hardware.yaml'))
ENERGY_MONITOR = NodeSpec('snake_gait', 'energy_monitor', 'energy_monitor',
                          ('energy_monitor.yaml',))
SIM = NodeSpec('snake_sim', 'sim_node', 'sim_node', ('sim.yaml',))
BRIDGE = NodeSpec('snake_hw_bridge', 'bridge_node', 'bridge_node', ('bridge.yaml',))
# Optional in both stacks (launch argument ``record:=true``, starter option);
# the bag path is passed as its command-line argument, see :func:`command_line`.
RECORDER = NodeSpec('snake_sim', 'record', 'recorder')

# Order is start order: the robot side (sim or bridge) comes up before the gait
# so the first trajectory is not lost; the monitor last.
STACKS: Mapping[str, tuple[NodeSpec, ...]] = {
    'sim': (SIM, GAIT, ENERGY_MONITOR),
    'hardware': (BRIDGE, GAIT_HARDWARE, ENERGY_MONITOR),
}

# Bags go under this directory unless a path is given (relative to the
# working directory; the docker services mount /bags there).
BAG_DIR_ENV = 'SNAKE_BAG_DIR'
DEFAULT_BAG_DIR = 'bags'


@dataclass(frozen=True)
class LaunchArgument:
    """A launch argument (``name:=value``) of a stack, also a starter option.

    ``node`` set: the argument is that node's parameter of the same name, given
    after its parameter files.  ``node`` None: read by the launcher itself
    (``record``, ``bag``).
    """

    name: str
    default: str
    description: str
    node: NodeSpec | None = None


def _common_arguments(stack_name: str, stamp: str) -> tuple[LaunchArgument, ...]:
    return (
        LaunchArgument('record', 'false', 'true: also run the bag recorder (snake_sim record)'),
        LaunchArgument('bag', default_bag_path(stack_name, stamp),
                       f'bag directory to create when record:=true (default under '
                       f'${BAG_DIR_ENV} or ./{DEFAULT_BAG_DIR})'),
    )


# The hardware stack's CAN bus: bridge_node's python-can parameters.  The
# defaults are bridge.yaml's, repeated so that ``ros2 launch -s`` shows them.
_CAN_ARGUMENTS = (
    LaunchArgument('interface', 'socketcan',
                   'python-can interface of the bridge: socketcan (can0, vcan0) or virtual',
                   BRIDGE),
    LaunchArgument('channel', 'can0', 'CAN channel of the bridge: can0 on the robot, vcan0 '
                   'with the module emulator', BRIDGE),
)
_STACK_ARGUMENTS = {'sim': (), 'hardware': _CAN_ARGUMENTS}


def stack(name: str, record: bool = False) -> tuple[NodeSpec, ...]:
    """The node specs of stack ``name`` ('sim' or 'hardware'), recorder last if asked."""
    try:
        specs = STACKS[name]
    except KeyError:
        raise ValueError(f'unknown stack {name!r}; choose one of {sorted(STACKS)}') from None
    return specs + (RECORDER,) if record else specs


def launch_arguments(stack_name: str, stamp: str | None = None) -> tuple[LaunchArgument, ...]:
    """The arguments of ``<stack_name>.launch.py`` (``stamp`` names the default bag)."""
    stack(stack_name)   # validates the name
    stamp = stamp or time.strftime('%Y%m%d-%H%M%S')
    return _common_arguments(stack_name, stamp) + _STACK_ARGUMENTS[stack_name]


def node_parameters(spec: NodeSpec, arguments: Iterable[LaunchArgument],
                    values: Mapping[str, object]) -> dict:
    """Parameters of ``spec`` set by launch arguments: ``{name: values[name]}``."""
    return {argument.name: values[argument.name] for argument in arguments
            if argument.node == spec}


def default_bag_path(stack_name: str, stamp: str) -> str:
    """``$SNAKE_BAG_DIR/<stack>_<stamp>`` (default ``bags/...``): a new directory per run."""
    return str(Path(os.environ.get(BAG_DIR_ENV, DEFAULT_BAG_DIR)) / f'{stack_name}_{stamp}')


def recorder_arguments(bag_path: object) -> list:
    """The recorder's own arguments (snake_sim ``record --output DIR``)."""
    return ['--output', bag_path]


def package_prefix(package: str, install_root: Path) -> Path:
    """Install prefix of ``package`` under a colcon install directory.

    Handles colcon's default isolated layout (``install/<pkg>/``) and
    ``--merge-install`` or ``/opt/ros/<distro>`` style merged layouts.
    """
    install_root = Path(install_root)
    isolated = install_root / package
    return isolated if (isolated / 'share' / package).is_dir() else install_root


def executable_path(spec: NodeSpec, install_root: Path) -> Path:
    """``<prefix>/lib/<package>/<executable>``, where ``ros2 run`` looks."""
    return package_prefix(spec.package, install_root) / 'lib' / spec.package / spec.executable


def config_dir(install_root: Path) -> Path:
    """``share/snake_bringup/config`` of the install tree."""
    return package_prefix(CONFIG_PACKAGE, install_root) / 'share' / CONFIG_PACKAGE / 'config'


def parameter_file_paths(spec: NodeSpec, config: Path) -> list[Path]:
    """``spec``'s parameter files in directory ``config``, in application order."""
    return [Path(config) / name for name in spec.parameter_files]


def ros_arguments(spec: NodeSpec, config: Path,
                  parameters: Mapping[str, object] | None = None) -> list[str]:
    """The ``--ros-args`` tail: node name remap, parameter files, then overrides.

    ``config`` is the directory holding the parameter files (:func:`config_dir`
    of an install, or the source ``snake_bringup/config``).  ``parameters``
    override the files (rcl applies ``--params-file`` and ``-p`` in command-line
    order, later wins); values are written in YAML syntax (``true``/``false``).
    """
    args = ['--ros-args', '-r', f'__node:={spec.name}']
    for path in parameter_file_paths(spec, config):
        args += ['--params-file', str(path)]
    for key, value in (parameters or {}).items():
        args += ['-p', f'{key}:={_yaml_scalar(value)}']
    return args


def command_line(spec: NodeSpec, install_root: Path,
                 parameters: Mapping[str, object] | None = None,
                 arguments: Iterable[str] = ()) -> list[str]:
    """argv that starts ``spec`` from the install tree, as ``ros2 run`` would.

    ``arguments`` are the executable's own (non-ROS) arguments, e.g. the bag
    path of the recorder; ``parameters`` override the parameter file.
    """
    return ([str(executable_path(spec, install_root)), *arguments]
            + ros_arguments(spec, config_dir(install_root), parameters))


def stack_command_lines(stack_name: str, install_root: Path,
                        **values: object) -> list[tuple[NodeSpec, list[str]]]:
    """Every process of ``<stack_name>.launch.py`` as (spec, argv), for the starter.

    ``values`` are launch arguments (``record=True``, ``bag='...'``,
    ``channel='vcan0'``); the others take their defaults, as in ``ros2 launch``.
    """
    arguments = launch_arguments(stack_name)
    unknown = set(values) - {argument.name for argument in arguments}
    if unknown:
        raise ValueError(f'{stack_name} stack has no launch argument {sorted(unknown)}; '
                         f'it has {[argument.name for argument in arguments]}')
    settings = {argument.name: argument.default for argument in arguments}
    settings.update({name: _yaml_scalar(value) for name, value in values.items()})
    commands = []
    for spec in stack(stack_name, record=settings['record'] == 'true'):
        own = recorder_arguments(settings['bag']) if spec == RECORDER else ()
        commands.append((spec, command_line(spec, install_root,
                                            node_parameters(spec, arguments, settings), own)))
    return commands


def launch_node_arguments(spec: NodeSpec, config: Path,
                          parameters: Mapping[str, object] | None = None,
                          arguments: Iterable[str] = ()) -> dict:
    """Keyword arguments of ``launch_ros.actions.Node`` for ``spec``.

    The launch-file twin of :func:`command_line`: same executable, node name,
    parameter files in the same order, then ``parameters`` (values may be
    launch substitutions), then the executable's own ``arguments``.
    """
    files = [str(path) for path in parameter_file_paths(spec, config)]
    return {
        'package': spec.package,
        'executable': spec.executable,
        'name': spec.name,
        'parameters': files + ([dict(parameters)] if parameters else []),
        'arguments': list(arguments),
        'output': 'screen',
    }


def _yaml_scalar(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)
