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
the hardware stack layers ``gait_hardware.yaml`` over ``gait.yaml``.  The
launch argument ``params_file:=FILE`` layers one more file, the user's, over
every process's own (a slow machine's rates and watchdogs, say: see
``tests/vcan/test_vcan_hardware_launch.py`` for the emulated CPU's).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping

from snake_description.description import load_description

CONFIG_PACKAGE = 'snake_bringup'


@dataclass(frozen=True)
class NodeSpec:
    """One process of a stack.

    ``package``/``executable`` name the console script installed to
    ``lib/<package>/<executable>``; ``name`` is the ROS node name it runs
    under (``__node`` remap); ``parameter_files`` are basenames in
    ``share/snake_bringup/config/``, applied in order (empty: node defaults;
    an absolute path is taken as is: ``params_file:=``).
    ``remap_name`` False: a process of several nodes that keep their own
    names (``name`` then only labels the process and its log).
    """

    package: str
    executable: str
    name: str
    parameter_files: tuple[str, ...] = ()
    remap_name: bool = True


GAIT = NodeSpec('snake_gait', 'gait_node', 'gait_node', ('gait.yaml',))
# On the robot the gait waits for ``/gait_node/enable`` so the operator enables
# the modules first, with the body straight (see docs/on_the_robot.md).
GAIT_HARDWARE = NodeSpec('snake_gait', 'gait_node', 'gait_node',
                         ('gait.yaml', 'gait_hardware.yaml'))
ENERGY_MONITOR = NodeSpec('snake_energy', 'energy_monitor', 'energy_monitor',
                          ('energy_monitor.yaml',))
SIM = NodeSpec('snake_sim', 'sim_node', 'sim_node', ('sim.yaml',))
BRIDGE = NodeSpec('snake_hw_bridge', 'bridge_node', 'bridge_node', ('bridge.yaml',))
# emulator:=true: the nine modules on the bridge's (virtual CAN) channel, node defaults.
EMULATOR = NodeSpec('snake_hw_bridge', 'module_emulator', 'module_emulator')
# loopback:=true: bridge_node and module_emulator in one process on a python-can
# virtual bus (a virtual bus exists only inside one process); bridge.yaml applies
# to its bridge_node, loopback.yaml (looser watchdogs) to both nodes.
LOOPBACK = NodeSpec('snake_hw_bridge', 'bridge_loopback', 'bridge_loopback',
                    ('bridge.yaml', 'loopback.yaml'), remap_name=False)
# Optional in both stacks (launch argument ``record:=true``, starter option);
# the bag path is passed as its command-line argument, see :func:`command_line`.
RECORDER = NodeSpec('snake_energy', 'record', 'recorder')
# Optional in both stacks (``terrain:=true``): the ground's friction from /joint_states.
TERRAIN = NodeSpec('snake_sim', 'terrain_estimator', 'terrain_estimator')

# Order is start order: the robot side (sim or bridge) comes up before the gait
# so the first trajectory is not lost; the monitor last.
STACKS: Mapping[str, tuple[NodeSpec, ...]] = {
    'sim': (SIM, GAIT, ENERGY_MONITOR),
    'hardware': (BRIDGE, GAIT_HARDWARE, ENERGY_MONITOR),
}

# Parameters every process of a stack gets: the sim stack runs on the sim's
# /clock (sim.yaml: publish_clock), so a machine too slow for real time runs
# the whole stack slower, with the same physics.
STACK_PARAMETERS: Mapping[str, Mapping[str, object]] = {'sim': {'use_sim_time': True}}

# Bags go under this directory unless a path is given (relative to the
# working directory; the docker services mount /bags there).
BAG_DIR_ENV = 'SNAKE_BAG_DIR'
DEFAULT_BAG_DIR = 'bags'


TRUE_FALSE = ('true', 'false')


@dataclass(frozen=True)
class LaunchArgument:
    """A launch argument (``name:=value``) of a stack, also a starter option.

    ``nodes``: the argument is each of these nodes' parameter of the same name,
    given after its parameter files; empty: read by the launcher itself
    (``record``, ``terrain``, ``bag``, ``params_file``, ``emulator``, ``loopback``).
    ``choices``: the only values accepted (an enumerated argument:
    ``DeclareLaunchArgument(choices=...)`` in the launch files); ``check``:
    raises ValueError for a bad free-form value.
    """

    name: str
    default: str
    description: str
    nodes: tuple[NodeSpec, ...] = ()
    choices: tuple[str, ...] | None = None
    check: Callable[[str], None] | None = None

    def validate(self, value: str) -> None:
        """ValueError with a one-line reason if ``value`` is not accepted."""
        if self.choices is not None and value not in self.choices:
            raise ValueError(f'{self.name}:={value!r} is not one of {", ".join(self.choices)}')
        if self.check is not None:
            try:
                self.check(value)
            except ValueError as error:
                raise ValueError(f'{self.name}:={value!r}: {error}') from None


def _common_arguments(stack_name: str, stamp: str) -> tuple[LaunchArgument, ...]:
    return (
        LaunchArgument('record', 'false', 'true: also run the bag recorder (snake_sim record)',
                       choices=TRUE_FALSE),
        LaunchArgument('terrain', 'false', 'true: also run the friction estimator '
                       '(snake_sim terrain_estimator: C_T, C_N from /joint_states)',
                       choices=TRUE_FALSE),
        LaunchArgument('bag', default_bag_path(stack_name, stamp),
                       f'bag directory to create when record:=true (default under '
                       f'${BAG_DIR_ENV} or ./{DEFAULT_BAG_DIR})', check=_non_empty),
        LaunchArgument('params_file', '',
                       'a ROS parameter file applied to every process of the stack after its '
                       'own files (top-level keys: node names, e.g. bridge_node, '
                       'module_emulator, gait_node, energy_monitor), e.g. lower rates and '
                       "looser watchdogs for a slow machine; '' = none. Launch arguments "
                       '(channel:=...) still override it', check=_parameter_file),
    )


def _non_empty(value: str) -> None:
    if not value.strip():
        raise ValueError('must not be empty')


def _parameter_file(value: str) -> None:
    if value and not Path(value).is_file():
        raise ValueError('no such file')


def _real_time_factor(value: str) -> None:
    try:
        number = float(value)
    except ValueError:
        raise ValueError('must be a number (simulated s per wall s)') from None
    if not (math.isfinite(number) and 1e-3 <= number <= 1e3):
        raise ValueError('must be in [0.001, 1000] (simulated s per wall s)')


def _sim_arguments() -> tuple[LaunchArgument, ...]:
    robot = load_description()
    return (
        LaunchArgument('surface', robot.default_surface,
                       "ground of the sim and C_T of the monitor's tow efficiency: a surface "
                       'of the robot description', (SIM, ENERGY_MONITOR),
                       choices=tuple(sorted(robot.surfaces))),
        LaunchArgument('friction', 'viscous', 'friction model of the sim', (SIM,),
                       choices=('viscous', 'coulomb')),
        LaunchArgument('real_time_factor', '1.0',
                       'simulated s per wall s the sim aims at (it runs slower if the machine '
                       'cannot keep up: every node is on /clock)', (SIM,),
                       check=_real_time_factor),
    )


# The hardware stack's CAN bus: bridge_node's python-can parameters (and the
# module emulator's with emulator:=true).  The defaults are bridge.yaml's,
# repeated so that ``ros2 launch -s`` shows them.
def _can_arguments() -> tuple[LaunchArgument, ...]:
    return (
        LaunchArgument('interface', 'socketcan',
                       'python-can interface of the bridge: socketcan (can0, vcan0); virtual '
                       'only with loopback:=true (a virtual bus exists inside one process)',
                       (BRIDGE, EMULATOR), choices=('socketcan', 'virtual')),
        LaunchArgument('channel', 'can0', 'CAN channel of the bridge: can0 on the robot, vcan0 '
                       'with emulator:=true', (BRIDGE, EMULATOR), check=_non_empty),
        LaunchArgument('emulator', 'false',
                       'true: also run module_emulator (the nine modules) on the same channel, '
                       'a virtual CAN channel (vcan0)', choices=TRUE_FALSE),
        LaunchArgument('loopback', 'false',
                       'true: bridge and emulated modules in one process (bridge_loopback) on '
                       "a python-can virtual bus: no CAN hardware or vcan; interface and "
                       'channel are not used', choices=TRUE_FALSE),
    )


_STACK_ARGUMENTS: Mapping[str, Callable[[], tuple[LaunchArgument, ...]]] = {
    'sim': _sim_arguments, 'hardware': _can_arguments}


def stack(name: str, record: bool = False) -> tuple[NodeSpec, ...]:
    """The node specs of stack ``name`` ('sim' or 'hardware') with its default
    arguments, recorder last if asked (see :func:`stack_processes` for the others)."""
    try:
        specs = STACKS[name]
    except KeyError:
        raise ValueError(f'unknown stack {name!r}; choose one of {sorted(STACKS)}') from None
    return specs + (RECORDER,) if record else specs


def launch_arguments(stack_name: str, stamp: str | None = None) -> tuple[LaunchArgument, ...]:
    """The arguments of ``<stack_name>.launch.py`` (``stamp`` names the default bag)."""
    stack(stack_name)   # validates the name
    stamp = stamp or time.strftime('%Y%m%d-%H%M%S')
    return _common_arguments(stack_name, stamp) + _STACK_ARGUMENTS[stack_name]()


def resolve_arguments(stack_name: str, given: Mapping[str, object],
                      arguments: Iterable[LaunchArgument] | None = None) -> dict[str, str]:
    """Every launch argument of the stack as text, defaults filled in, all checked.

    Raises ValueError with a one-line reason for an unknown name, a value not
    among an argument's choices, a bad free-form value or a combination that
    cannot work; nothing is started before this returns (the starter calls it
    first, the launch files from the one OpaqueFunction that builds the nodes).
    """
    arguments = tuple(arguments or launch_arguments(stack_name))
    unknown = set(given) - {argument.name for argument in arguments}
    if unknown:
        raise ValueError(f'{stack_name} stack has no launch argument {sorted(unknown)}; '
                         f'it has {[argument.name for argument in arguments]}')
    settings = {argument.name: argument.default for argument in arguments}
    settings.update({name: _yaml_scalar(value) for name, value in given.items()})
    for argument in arguments:
        argument.validate(settings[argument.name])
    if settings['record'] == 'true' and Path(settings['bag']).exists():
        raise ValueError(f'bag:={settings["bag"]!r} exists; record:=true creates a new bag '
                         'directory')
    if stack_name == 'hardware':
        _check_bus(settings)
    return settings


def _check_bus(settings: Mapping[str, str]) -> None:
    loopback, emulator = settings['loopback'] == 'true', settings['emulator'] == 'true'
    if loopback and emulator:
        raise ValueError('loopback:=true already runs the emulated modules in the bridge\'s '
                         'process; drop emulator:=true')
    if loopback:
        return
    if settings['interface'] == 'virtual':
        raise ValueError("interface:=virtual cannot work with the bridge in a process of its "
                         "own: python-can's virtual bus exists only inside one process, so no "
                         'module would answer; use loopback:=true (bridge and emulated modules '
                         'in one process), or emulator:=true channel:=vcan0 on a machine with vcan')
    if emulator and not settings['channel'].startswith('vcan'):
        raise ValueError(f'emulator:=true plays the modules on channel {settings["channel"]!r}; '
                         'use a virtual CAN channel (channel:=vcan0), never one where real '
                         'modules may answer')


def stack_processes(stack_name: str, settings: Mapping[str, str],
                    arguments: Iterable[LaunchArgument] | None = None
                    ) -> list[tuple[NodeSpec, dict, list]]:
    """(spec, parameters, own arguments) of every process, in start order.

    ``settings`` come from :func:`resolve_arguments`.  Parameters: the stack's
    own (``use_sim_time`` in the sim stack), then those set by launch
    arguments, typed (bool, float, str).  ``params_file`` (if set) is appended,
    as an absolute path, to every spec's parameter files.  Every process is
    essential: the launch files and the starter end the whole stack when one exits.
    """
    arguments = tuple(arguments or launch_arguments(stack_name))
    specs = list(stack(stack_name, record=settings['record'] == 'true'))
    if settings.get('terrain') == 'true':
        specs.insert(len(specs) - (specs[-1] == RECORDER), TERRAIN)    # before the recorder
    if stack_name == 'hardware':
        if settings['loopback'] == 'true':
            specs[specs.index(BRIDGE)] = LOOPBACK
        elif settings['emulator'] == 'true':
            specs.insert(specs.index(BRIDGE), EMULATOR)   # modules up before the bridge
    processes = []
    for spec in specs:
        parameters = dict(STACK_PARAMETERS.get(stack_name, {}))
        parameters.update({argument.name: _typed(argument, settings[argument.name])
                           for argument in arguments if spec in argument.nodes})
        own = recorder_arguments(settings['bag']) if spec == RECORDER else []
        if settings.get('params_file'):
            spec = dataclasses.replace(spec, parameter_files=spec.parameter_files + (
                str(Path(settings['params_file']).resolve()),))
        processes.append((spec, parameters, own))
    return processes


def _typed(argument: LaunchArgument, value: str) -> object:
    if argument.choices == TRUE_FALSE:
        return value == 'true'
    if argument.check is _real_time_factor:
        return float(value)
    return value


def default_bag_path(stack_name: str, stamp: str) -> str:
    """``$SNAKE_BAG_DIR/<stack>_<stamp>`` (default ``bags/...``): a new directory per run."""
    return str(Path(os.environ.get(BAG_DIR_ENV, DEFAULT_BAG_DIR)) / f'{stack_name}_{stamp}')


def recorder_arguments(bag_path: object) -> list:
    """The recorder's own arguments (snake_sim ``record --output DIR``)."""
    return ['--output', bag_path]


def install_root() -> Path:
    """The colcon install directory holding snake_bringup (found through the ament index)."""
    from ament_index_python.packages import get_package_prefix
    prefix = Path(get_package_prefix(CONFIG_PACKAGE))
    return prefix.parent if prefix.name == CONFIG_PACKAGE else prefix


def launch_argument(text: str) -> tuple[str, str]:
    """``NAME:=VALUE`` as (name, value), as ``ros2 launch`` reads it; ValueError otherwise."""
    name, sep, value = text.partition(':=')
    if not sep or not name:
        raise ValueError(f'launch arguments look like NAME:=VALUE, got {text!r}')
    return name, value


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
    args = ['--ros-args'] + (['-r', f'__node:={spec.name}'] if spec.remap_name else [])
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
    All are checked before anything is built (ValueError, see :func:`resolve_arguments`).
    """
    arguments = launch_arguments(stack_name)
    settings = resolve_arguments(stack_name, values, arguments)
    return [(spec, command_line(spec, install_root, parameters, own))
            for spec, parameters, own in stack_processes(stack_name, settings, arguments)]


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
        'name': spec.name if spec.remap_name else None,
        'parameters': files + ([dict(parameters)] if parameters else []),
        'arguments': list(arguments),
        'output': 'screen',
    }


def _yaml_scalar(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)
