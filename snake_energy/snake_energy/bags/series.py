"""The bag's messages as NumPy time series, ROS-free.

This is the bags package's one module that knows message fields: it reads the
dataclasses rosbags decodes (field names as in the .msg files), never rclpy
messages.  Times are int ns since the epoch, each topic on the time base and
clock :mod:`.clocks` chooses for it (:attr:`BagSeries.time_bases`,
:attr:`BagSeries.clock_offsets_s`, :attr:`BagSeries.clock_shifts_s`).

The sim node's cumulative energy integrals (``/diagnostics`` keys
:data:`SIM_LEDGER_KEYS`, sim only) become a :class:`SimEnergyLedger`, timed by
their message's header stamp like any topic, under the source name
``'/diagnostics [<status name>]'``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Iterable

import numpy as np

from snake_description import interface, trajectory_sampling
from snake_description.serpenoid_params import SerpenoidParams

from .clocks import CLOCK_TOLERANCE_NS, TopicClocks, duration_to_ns, stamp_to_ns
from .reader import BagError, BagReader
from .sim_ledger import SIM_LEDGER_KEYS, SimEnergyLedger

# DiagnosticStatus keys of the gait node's status (snake_gait gait_node).
GAIT_PARAMETER_KEYS = ('alpha', 'beta', 'gamma', 'omega')
GAIT_STATE_KEY = 'state'
ENABLED_STATES = {'starting': True, 'running': True, 'stopping': False, 'stopped': False}
# DiagnosticStatus keys of the robot's physical constants (snake_sim sim_node):
# the viscous tangential coefficient C_T (1/s) and the total mass (kg).
C_T_KEY = 'c_t'
TOTAL_MASS_KEY = 'total_mass'


@dataclasses.dataclass(frozen=True)
class JointStates:
    """sensor_msgs/JointState samples: t_ns (T,), arrays (T, n) in rad, rad/s, N*m."""
    t_ns: np.ndarray
    names: tuple
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclasses.dataclass(frozen=True)
class Odometry:
    """nav_msgs/Odometry: t_ns (K,), base_link position xy m (K, 2) and yaw rad (K,) in odom
    (REP-105; bags recorded before the sim followed it carry the COM and mean heading)."""
    t_ns: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    def shifted(self, ns: int) -> Odometry:
        return dataclasses.replace(self, t_ns=self.t_ns + ns)


@dataclasses.dataclass(frozen=True)
class TrajectoryReference:
    """The commanded joint angles as the simulator's trajectory buffer and a trajectory
    controller follow them (:mod:`snake_description.trajectory_sampling`).

    knots_ns (K,), positions rad (K, n) and velocities rad/s (K, n, NaN where a point
    had none), joints in the joint-state order: each message's points until the next
    message's first point, which supersedes them; cubic Hermite between points with
    velocities, else linear.
    """
    knots_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    def shifted(self, ns: int) -> TrajectoryReference:
        return dataclasses.replace(self, knots_ns=self.knots_ns + ns)

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        """rad (T, n) at t_ns (T,); NaN outside the knots' time span."""
        origin = self.knots_ns[0]    # seconds from it: float epoch seconds would lose ~0.2 us
        return trajectory_sampling.sample_followed(
            (self.knots_ns - origin) * 1e-9, self.positions, self.velocities,
            (np.asarray(t_ns, dtype=np.int64) - origin) * 1e-9)


@dataclasses.dataclass(frozen=True)
class GaitStatus:
    """The gait node's state at t_ns: its current shape, and whether it is on."""
    t_ns: int
    params: SerpenoidParams
    enabled: bool | None   # None: the status has no 'state' key


@dataclasses.dataclass(frozen=True)
class BagSeries:
    """Everything the report needs from one bag."""
    joint_states: JointStates
    odometry: Odometry | None
    reference: TrajectoryReference | None
    gait: tuple            # of GaitStatus, in time order
    c_t: float | None      # 1/s, from a diagnostics key 'c_t' if any status had one
    total_mass: float | None   # kg, from a diagnostics key 'total_mass' likewise
    sim_ledger: SimEnergyLedger | None   # the sim's energy integrals (None: not a sim bag)
    time_bases: dict       # source -> 'header' | 'receive'
    clock_offsets_s: dict  # source -> s, measured: what would put it on the joint-state clock
    clock_shifts_s: dict   # source -> s added to its times (0: not shifted)
    align_clocks: bool     # header-stamped sources were shifted too
    warnings: tuple        # of str


def _yaw(q) -> float:
    """rad, heading about z of a geometry_msgs/Quaternion (REP-103, CCW positive)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _read_topic(bag: BagReader, topic: str) -> Iterable[tuple[int, object]]:
    for raw in bag.raw_messages([topic]):
        yield raw.log_time_ns, bag.decode(raw)


def read_joint_states(bag: BagReader, topic: str, clocks: TopicClocks, warnings: list):
    names, rows, header_ns, log_ns = None, [], [], []
    skipped = 0
    for log_time, msg in _read_topic(bag, topic):
        n = len(msg.name)
        if names is None:
            names = tuple(msg.name)
        if tuple(msg.name) != names or len(msg.position) != n:
            skipped += 1
            continue
        if len(msg.velocity) != n or len(msg.effort) != n:
            raise BagError(f'{bag.path}: {topic} has no velocity or effort for every joint '
                           '(needed for power)')
        rows.append((msg.position, msg.velocity, msg.effort))
        header_ns.append(stamp_to_ns(msg.header.stamp))
        log_ns.append(log_time)
    if len(rows) < 2:
        raise BagError(f'{bag.path}: {topic} has {len(rows)} usable messages, need at least 2')
    if skipped:
        warnings.append(f'{topic}: skipped {skipped} messages with other joint names')
    t_ns = clocks.choose(topic, header_ns, log_ns)
    backwards = int(np.count_nonzero(np.diff(t_ns) < 0))
    if backwards:
        warnings.append(f'{topic}: time went backwards {backwards} times in arrival order '
                        '(two publishers, or a restarted source?)')
    order = np.argsort(t_ns, kind='stable')
    keep = order[np.concatenate(([True], np.diff(t_ns[order]) > 0))]
    if len(keep) < len(order):
        warnings.append(f'{topic}: dropped {len(order) - len(keep)} messages with repeated '
                        'time stamps')
    position, velocity, effort = (np.array([rows[i][k] for i in keep], dtype=float)
                                  for k in range(3))
    finite = np.all(np.isfinite(position) & np.isfinite(velocity) & np.isfinite(effort), axis=1)
    if not finite.all():
        warnings.append(f'{topic}: dropped {np.count_nonzero(~finite)} messages with NaN or '
                        'infinite values')
    if np.count_nonzero(finite) < 2:
        raise BagError(f'{bag.path}: {topic} has fewer than 2 finite messages')
    return JointStates(t_ns[keep][finite], names, position[finite], velocity[finite],
                       effort[finite])


def read_odometry(bag: BagReader, topic: str, clocks: TopicClocks) -> Odometry | None:
    header_ns, log_ns, xy, heading = [], [], [], []
    for log_time, msg in _read_topic(bag, topic):
        pose = msg.pose.pose
        header_ns.append(stamp_to_ns(msg.header.stamp))
        log_ns.append(log_time)
        xy.append((pose.position.x, pose.position.y))
        heading.append(_yaw(pose.orientation))
    if len(xy) < 2:
        return None
    t_ns = clocks.choose(topic, header_ns, log_ns)
    order = np.argsort(t_ns, kind='stable')
    keep = order[np.concatenate(([True], np.diff(t_ns[order]) > 0))]
    return Odometry(t_ns[keep], np.array(xy, dtype=float)[keep],
                    np.array(heading, dtype=float)[keep])


def read_reference(bag: BagReader, topic: str, joint_names: tuple, clocks: TopicClocks,
                   warnings: list) -> TrajectoryReference | None:
    messages = []   # (header stamp ns, log ns, offsets ns (P,), positions (P, n), velocities)
    for log_time, msg in _read_topic(bag, topic):
        try:
            columns = [list(msg.joint_names).index(name) for name in joint_names]
        except ValueError:
            continue
        points = [p for p in msg.points if len(p.positions) == len(msg.joint_names)]
        if points:
            messages.append((stamp_to_ns(msg.header.stamp), log_time,
                             np.array([duration_to_ns(p.time_from_start) for p in points]),
                             np.array([np.asarray(p.positions)[columns] for p in points]),
                             np.array([np.asarray(p.velocities)[columns]
                                       if len(p.velocities) == len(msg.joint_names)
                                       else np.full(len(columns), np.nan) for p in points])))
    if not messages:
        if bag.topics.get(topic):
            warnings.append(f'{topic}: no trajectory for the joints {", ".join(joint_names)}; '
                            'no reference or tracking error')
        return None
    starts = clocks.choose(topic, [m[0] for m in messages], [m[1] for m in messages])
    order = np.argsort(starts + np.array([m[2][0] for m in messages]), kind='stable')
    knots, positions, velocities = trajectory_sampling.followed_points(
        [(starts[k] + messages[k][2], messages[k][3], messages[k][4]) for k in order])
    if len(knots) < 2:
        return None
    return TrajectoryReference(knots.astype(np.int64), positions, velocities)


def read_diagnostics(bag: BagReader, topic: str, clocks: TopicClocks):
    """(gait statuses, sim energy ledger or None, {C_T_KEY: 1/s, TOTAL_MASS_KEY: kg} as found)
    from DiagnosticArrays."""
    entries, constants = [], {}   # entries: (header ns, log ns, params, enabled)
    ledger_rows, ledger_name = [], None   # rows: (header ns, log ns, *SIM_LEDGER_KEYS values)
    for log_time, msg in _read_topic(bag, topic):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            for key in (C_T_KEY, TOTAL_MASS_KEY):
                value = _as_float(values.get(key, ''))
                if value is not None and value > 0:
                    constants[key] = value
            integrals = [_as_float(values.get(key, '')) for key in SIM_LEDGER_KEYS]
            if all(v is not None for v in integrals):
                ledger_name = ledger_name or status.name
                ledger_rows.append((stamp_to_ns(msg.header.stamp), log_time, *integrals))
            if not all(k in values for k in GAIT_PARAMETER_KEYS):
                continue
            numbers = [_as_float(values[k]) for k in GAIT_PARAMETER_KEYS]
            if any(v is None for v in numbers) or numbers[0] < 0:
                continue
            state = values.get(GAIT_STATE_KEY)
            entries.append((stamp_to_ns(msg.header.stamp), log_time,
                            SerpenoidParams(*numbers), ENABLED_STATES.get(state)))
    statuses = ()
    if entries:
        t_ns = clocks.choose(topic, [e[0] for e in entries], [e[1] for e in entries])
        statuses = tuple(sorted((GaitStatus(int(t), e[2], e[3]) for t, e in zip(t_ns, entries)),
                                key=lambda s: s.t_ns))
    ledger = None
    if len(ledger_rows) >= 2:
        header_ns, log_ns, *integrals = zip(*ledger_rows)
        # A source of its own: the sim shares the topic with other nodes' statuses.
        source = f'{topic} [{ledger_name}]'
        t_ns = clocks.choose(source, header_ns, log_ns)
        ledger = SimEnergyLedger(source, t_ns, *(np.array(v, dtype=float) for v in integrals))
    return statuses, ledger, constants


def _as_float(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def read_series(bag: BagReader, *, joint_states_topic: str = interface.JOINT_STATES_TOPIC,
                odom_topic: str = interface.ODOM_TOPIC,
                trajectory_topic: str = interface.TRAJECTORY_TOPIC,
                diagnostics_topic: str = interface.DIAGNOSTICS_TOPIC,
                align_clocks: bool = False) -> BagSeries:
    """Read the stack's topics from an open bag; BagError without joint states.

    align_clocks: also shift header-stamped topics onto the joint-state clock
    by their median receive-latency difference (publishers on machines with
    unsynchronised clocks); see the module doc.
    """
    if joint_states_topic not in bag.topics:
        present = ', '.join(sorted(bag.topics)) or 'none'
        raise BagError(f'{bag.path}: no {joint_states_topic} in the bag (topics: {present})')
    clocks = TopicClocks()
    warnings: list = []
    joints = read_joint_states(bag, joint_states_topic, clocks, warnings)
    odometry = read_odometry(bag, odom_topic, clocks)
    if odometry is None and odom_topic == interface.ODOM_TOPIC:
        # A robot without motion capture: the terrain estimator's model odometry.
        odometry = read_odometry(bag, interface.MODEL_ODOM_TOPIC, clocks)
        if odometry is not None:
            odom_topic = interface.MODEL_ODOM_TOPIC
            warnings.append(f'no {interface.ODOM_TOPIC}: speed, cost of transport and tow '
                            f'efficiency from {interface.MODEL_ODOM_TOPIC} (the model '
                            'odometry of the terrain estimator)')
    reference = read_reference(bag, trajectory_topic, joints.names, clocks, warnings)
    gait, ledger, constants = read_diagnostics(bag, diagnostics_topic, clocks)
    offsets = {source: clocks.offset_ns(source, joint_states_topic) for source in clocks.bases}
    shifts = {source: clocks.shift_ns(source, joint_states_topic, align_clocks)
              for source in clocks.bases}
    for source, offset in offsets.items():
        if shifts[source]:
            warnings.append(f'{source} is timed {offset * 1e-9:+.3f} s off the '
                            f'{joint_states_topic} clock (median receive-time offsets); '
                            'shifted onto it')
    unshifted = [f'{source} {offset * 1e-9:+.3f} s' for source, offset in offsets.items()
                 if abs(offset) > CLOCK_TOLERANCE_NS and not shifts[source]]
    if unshifted:
        warnings.append(f'receive latencies differ from {joint_states_topic}\'s (median): '
                        f'{", ".join(unshifted)}; not shifted, the header stamps are taken as '
                        'one clock (align_clocks / --align-clocks for publishers on machines '
                        'with unsynchronised clocks)')
    if odometry is not None and shifts.get(odom_topic):
        odometry = odometry.shifted(shifts[odom_topic])
    if reference is not None and shifts.get(trajectory_topic):
        reference = reference.shifted(shifts[trajectory_topic])
    if gait and shifts.get(diagnostics_topic):
        gait = tuple(dataclasses.replace(g, t_ns=g.t_ns + shifts[diagnostics_topic])
                     for g in gait)
    if ledger is not None and shifts.get(ledger.source):
        ledger = ledger.shifted(shifts[ledger.source])
    return BagSeries(joints, odometry, reference, gait, constants.get(C_T_KEY),
                     constants.get(TOTAL_MASS_KEY), ledger, dict(clocks.bases),
                     {source: offset * 1e-9 for source, offset in offsets.items()},
                     {source: shift * 1e-9 for source, shift in shifts.items()},
                     align_clocks, tuple(warnings))
