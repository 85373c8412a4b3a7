"""Load and validate the robot description (``config/snake.yaml``).

ROS-free: only the standard library and PyYAML. Every other package gets the
robot's geometry, limits, gains, CAN ids and surfaces from here, so a value is
written once. Units are SI; links and joints are numbered from the tail,
starting at 1 as in the paper (``joint_i`` joins ``link_i`` to ``link_{i+1}``).
"""
from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Mapping

import yaml

SCHEMA_VERSION = 1
# m/s^2, standard gravity (CGPM 1901). The one g of the stack: the Coulomb friction's
# normal load and the cost of transport read ``SnakeDescription.gravity``, which is this
# unless the YAML's ``environment.gravity`` says otherwise.
STANDARD_GRAVITY = 9.80665
DEFAULT_DESCRIPTION_PATH = Path(__file__).resolve().parent / 'config' / 'snake.yaml'


class DescriptionError(ValueError):
    """A missing or wrong value in the description; the message names the key."""


@dataclasses.dataclass(frozen=True)
class LinkSpec:
    length: float      # m, joint to joint
    mass: float        # kg
    width: float       # m (inertia, markers)
    inertia_zz: float  # kg*m^2 about the CM, z axis


@dataclasses.dataclass(frozen=True)
class JointLimits:
    position: float  # rad, symmetric
    velocity: float  # rad/s
    torque: float    # N*m


@dataclasses.dataclass(frozen=True)
class JointStop:
    """The mechanical stop at +-JointLimits.position, as a contact spring-damper."""
    stiffness: float  # N*m/rad past the stop
    damping: float    # N*m*s/rad past the stop


NO_STOP_FORCE = JointStop(0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class ServoGains:
    kp: float             # N*m/rad
    kd: float             # N*m*s/rad
    rotor_inertia: float  # kg*m^2


@dataclasses.dataclass(frozen=True)
class CanSpec:
    node_ids: tuple[int, ...]  # one per module, tail to head
    bitrate: int               # bit/s


@dataclasses.dataclass(frozen=True)
class GaitDefaults:
    speed_per_omega: float     # m/s per rad/s (calibrated by simulation: snake.yaml says how)
    yaw_rate_per_gamma: float  # (rad/s) per (rad/s * rad)
    max_omega: float           # rad/s
    amplitude_rate: float      # rad/s
    ramp_time: float           # s


@dataclasses.dataclass(frozen=True)
class Surface:
    name: str
    c_t: float   # 1/s, viscous tangential coefficient per unit mass
    c_n: float   # 1/s, viscous normal coefficient per unit mass
    mu_t: float  # Coulomb tangential coefficient
    mu_n: float  # Coulomb normal coefficient

    @property
    def ratio(self) -> float:
        """C_T/C_N, the paper's friction ratio."""
        return self.c_t / self.c_n


@dataclasses.dataclass(frozen=True)
class SnakeDescription:
    robot_name: str
    n_links: int
    link: LinkSpec
    joint_names: tuple[str, ...]
    limits: JointLimits
    servo: ServoGains
    can: CanSpec
    gait: GaitDefaults
    surfaces: Mapping[str, Surface]
    default_surface: str
    source: str = '<memory>'
    gravity: float = STANDARD_GRAVITY   # m/s^2, downward (REP-103 -z)
    stop: JointStop = NO_STOP_FORCE     # the loader always reads it from the YAML

    @property
    def n_joints(self) -> int:
        return self.n_links - 1

    @property
    def total_mass(self) -> float:
        """kg."""
        return self.n_links * self.link.mass

    @property
    def body_length(self) -> float:
        """m, tail tip to head tip."""
        return self.n_links * self.link.length

    def surface(self, name: str | None = None) -> Surface:
        """The named surface, or the default one."""
        key = self.default_surface if name is None else name
        try:
            return self.surfaces[key]
        except KeyError:
            raise DescriptionError(
                f'surfaces.{key}: unknown surface; known: {", ".join(sorted(self.surfaces))}'
            ) from None

    def with_overrides(self, *, n_links: int | None = None, length: float | None = None,
                       mass: float | None = None) -> SnakeDescription:
        """A copy with another number of links or link geometry (studies, CLI).

        Changing ``n_links`` renames the joints ``joint_1..joint_{n-1}`` and
        numbers the CAN nodes 1..n; the inertia is rescaled as a uniform box.
        """
        n = self.n_links if n_links is None else _check_int('links.count', n_links, 2)
        length_m = self.link.length if length is None else _check_pos('links.length', length)
        mass_kg = self.link.mass if mass is None else _check_pos('links.mass', mass)
        link = LinkSpec(length_m, mass_kg, self.link.width,
                        box_inertia(mass_kg, length_m, self.link.width))
        if n == self.n_links:
            names, ids = self.joint_names, self.can.node_ids
        else:
            names = tuple(f'joint_{i}' for i in range(1, n))
            ids = tuple(range(1, n + 1))
        return dataclasses.replace(self, n_links=n, link=link, joint_names=names,
                                   can=dataclasses.replace(self.can, node_ids=ids))


def box_inertia(mass: float, length: float, width: float) -> float:
    """kg*m^2: a uniform box's inertia about its CM, z axis."""
    return mass * (length ** 2 + width ** 2) / 12.0


def description_path() -> Path:
    """The YAML in use: ``$SNAKE_DESCRIPTION`` if set, else the installed default."""
    override = os.environ.get('SNAKE_DESCRIPTION')
    return Path(override) if override else DEFAULT_DESCRIPTION_PATH


def load_description(path: str | os.PathLike | None = None) -> SnakeDescription:
    """Read and validate a description YAML (default: :func:`description_path`)."""
    path = Path(path) if path is not None else description_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise DescriptionError(f'{path}: cannot read description: {exc.strerror}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DescriptionError(f'{path}: not valid YAML: {exc}') from None
    return parse_description(data, source=str(path))


def parse_description(data: Any, source: str = '<memory>') -> SnakeDescription:
    """Validate an already-parsed mapping; errors name the offending key."""
    root = _Section(data, '', source)
    version = root.int('schema_version', minimum=1)
    if version != SCHEMA_VERSION:
        raise DescriptionError(f'{source}: schema_version: expected {SCHEMA_VERSION}, got {version}')
    links = root.section('links')
    n_links = links.int('count', minimum=2)
    link = LinkSpec(links.positive('length'), links.positive('mass'),
                    links.positive('width'), links.positive('inertia_zz'))
    expected_inertia = box_inertia(link.mass, link.length, link.width)
    if not math.isclose(link.inertia_zz, expected_inertia, rel_tol=0.01):
        raise links.error('inertia_zz', f'{link.inertia_zz} does not match m*(L^2+w^2)/12 = '
                          f'{expected_inertia:.6g} within 1 %')

    joints = root.section('joints')
    names = joints.str_list('names')
    if len(names) != n_links - 1:
        raise joints.error('names', f'{len(names)} names for {n_links} links; need {n_links - 1}')
    if len(set(names)) != len(names):
        raise joints.error('names', 'joint names must be unique')
    limits = JointLimits(joints.positive('position_limit'), joints.positive('velocity_limit'),
                         joints.positive('torque_limit'))
    stop = JointStop(joints.positive('stop_stiffness'), joints.non_negative('stop_damping'))

    servo = root.section('servo')
    gains = ServoGains(servo.positive('kp'), servo.non_negative('kd'),
                       servo.non_negative('rotor_inertia'))

    can = root.section('can')
    node_ids = tuple(can.int_list('node_ids', minimum=1, maximum=31))
    if len(node_ids) != n_links:
        raise can.error('node_ids', f'{len(node_ids)} ids for {n_links} modules')
    if len(set(node_ids)) != len(node_ids):
        raise can.error('node_ids', 'CAN node ids must be unique')
    can_spec = CanSpec(node_ids, can.int('bitrate', minimum=10_000))

    gait = root.section('gait')
    gait_defaults = GaitDefaults(gait.positive('speed_per_omega'), gait.positive('yaw_rate_per_gamma'),
                                 gait.positive('max_omega'), gait.positive('amplitude_rate'),
                                 gait.positive('ramp_time'))

    surfaces_section = root.section('surfaces')
    default_surface = surfaces_section.str('default')
    surfaces = {}
    for name in surfaces_section.keys():
        if name == 'default':
            continue
        s = surfaces_section.section(name)
        surfaces[name] = Surface(name, s.positive('c_t'), s.positive('c_n'),
                                 s.positive('mu_t'), s.positive('mu_n'))
    if default_surface not in surfaces:
        raise surfaces_section.error('default', f'{default_surface!r} is not a listed surface')

    # Optional: descriptions written before it existed get standard gravity.
    gravity = root.section('environment').positive('gravity') if 'environment' in root.keys() \
        else STANDARD_GRAVITY

    return SnakeDescription(
        robot_name=root.str('robot_name'), n_links=n_links, link=link,
        joint_names=tuple(names), limits=limits, servo=gains, can=can_spec,
        gait=gait_defaults, surfaces=surfaces, default_surface=default_surface, source=source,
        gravity=gravity, stop=stop)


def _check_pos(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise DescriptionError(f'{key}: must be a positive finite number, got {value!r}')
    return float(value)


def _check_int(key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise DescriptionError(f'{key}: must be an integer >= {minimum}, got {value!r}')
    return value


class _Section:
    """One mapping of the YAML, with typed getters whose errors carry the key path."""

    def __init__(self, data: Any, path: str, source: str):
        if not isinstance(data, Mapping):
            where = path or 'top level'
            raise DescriptionError(f'{source}: {where}: expected a mapping, got {type(data).__name__}')
        self._data, self._path, self._source = data, path, source

    def _key(self, key: str) -> str:
        return f'{self._path}.{key}' if self._path else key

    def error(self, key: str, message: str) -> DescriptionError:
        return DescriptionError(f'{self._source}: {self._key(key)}: {message}')

    def keys(self):
        return list(self._data.keys())

    def _get(self, key: str) -> Any:
        if key not in self._data:
            raise self.error(key, 'missing')
        return self._data[key]

    def section(self, key: str) -> _Section:
        value = self._get(key)
        if not isinstance(value, Mapping):
            raise self.error(key, f'expected a mapping, got {type(value).__name__}')
        return _Section(value, self._key(key), self._source)

    def _number(self, key: str) -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(key, f'expected a finite number, got {value!r}')
        return float(value)

    def positive(self, key: str) -> float:
        value = self._number(key)
        if value <= 0:
            raise self.error(key, f'must be > 0, got {value!r}')
        return value

    def non_negative(self, key: str) -> float:
        value = self._number(key)
        if value < 0:
            raise self.error(key, f'must be >= 0, got {value!r}')
        return value

    def int(self, key: str, minimum: int | None = None, maximum: int | None = None) -> int:
        return self._check_int(key, self._get(key), minimum, maximum)

    def _check_int(self, key, value, minimum, maximum) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f'expected an integer, got {value!r}')
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise self.error(key, f'{value} outside [{minimum}, {maximum}]')
        return value

    def str(self, key: str) -> str:
        value = self._get(key)
        if not isinstance(value, str) or not value:
            raise self.error(key, f'expected a non-empty string, got {value!r}')
        return value

    def _list(self, key: str) -> list:
        value = self._get(key)
        if not isinstance(value, list) or not value:
            raise self.error(key, f'expected a non-empty list, got {value!r}')
        return value

    def str_list(self, key: str) -> list[str]:
        values = self._list(key)
        for v in values:
            if not isinstance(v, str) or not v:
                raise self.error(key, f'expected strings, got {v!r}')
        return values

    def int_list(self, key: str, minimum: int, maximum: int) -> list[int]:
        return [self._check_int(key, v, minimum, maximum) for v in self._list(key)]
