"""The energy report of a bag: figures per gait segment, JSON, CSV and plots.

ROS-free.  The figures are ``snake_energy.core.energy.energy_figures`` (the same
code as the live energy monitor) over each segment of
:mod:`snake_energy.bags.segments`; this module only cuts the series, picks the
inputs and writes the files.  Output files (all in one directory, written to
a temporary directory first and moved in only when every file is complete):

    report.json         the object :meth:`Report.as_dict` returns
    segments.csv        one row per segment, the scalar JSON keys as columns
    com_path.png        only when the bag has /odom
    joint_angles.png  joint_torques.png  power.png
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from snake_description import load_description
from snake_description.cli_types import nan_to_none
from snake_energy.core.energy import EnergyFigures, detect_period, energy_figures
from snake_energy.core.figures import body_com_and_heading

from . import plots
from .reader import BagError, BagReader
from .segments import Segment, segments_from_gait_status, segments_from_motion
from .series import BagSeries, read_series

SKIP_PERIODS = 2
# Poses that end this much before a segment's end cut its figures there (said in a note).
POSE_LAG_NOTED_NS = 200_000_000
FILE_NAMES = {
    'json': 'report.json',
    'csv': 'segments.csv',
    'com_path_png': 'com_path.png',
    'joint_angles_png': 'joint_angles.png',
    'joint_torques_png': 'joint_torques.png',
    'power_png': 'power.png',
}
GAIT_KEYS = ('alpha', 'beta', 'gamma', 'omega')
# A loss window the sim's diagnostics cover to within this fraction needs no note.
WINDOW_COVER_RTOL = 1e-3


@dataclasses.dataclass(frozen=True)
class LossFigures:
    """The sim's friction dissipation over a segment's averaging window (NaN: not a sim bag).

    From the differences of its cumulative energy integrals at the window ends.
    """
    power_loss: float = math.nan       # W, mean P_L (friction dissipation)
    kinetic_energy: float = math.nan   # J, mean K_E
    loss_ratio: float = math.nan       # 1/s, P_L / K_E (the paper's "%P_L", NOTES.md 4)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class SegmentResult:
    """One segment and its energy figures (times on the report's clock, s)."""
    segment: Segment
    figures: EnergyFigures
    losses: LossFigures = LossFigures()
    notes: tuple = ()


@dataclasses.dataclass(frozen=True)
class Report:
    """What :func:`analyse` found in a bag."""
    bag: Path
    storage: str
    t0_ns: int              # ns, the first joint state: time 0 of every *_s value
    end_s: float            # s, the last joint state
    results: tuple          # of SegmentResult
    segmentation: str       # 'gait_status', 'joint_motion' or 'whole_bag'
    total_mass: float       # kg
    total_mass_source: str  # 'option', 'diagnostics' or 'description'
    c_t: float              # 1/s
    c_t_source: str         # 'option', 'diagnostics' or 'description default surface'
    topics: dict            # topic -> {'type': str, 'messages': int}
    time_bases: dict        # source -> 'header' | 'receive'
    clock_offsets_s: dict   # source -> s, measured offset from the joint-state clock
    clock_shifts_s: dict    # source -> s added to put it on the joint-state clock
    align_clocks: bool      # header-stamped sources shifted too
    warnings: tuple
    recovery: dict | None = None   # what was read from an unfinished bag (recorder killed)

    def segment_dicts(self) -> list[dict]:
        rows = []
        for index, result in enumerate(self.results):
            seg = result.segment
            row = {'index': index,
                   'start_s': (seg.start_ns - self.t0_ns) * 1e-9,
                   'end_s': (seg.end_ns - self.t0_ns) * 1e-9,
                   'source': seg.source, 'enabled': seg.enabled}
            row.update({k: None if seg.params is None else getattr(seg.params, k)
                        for k in GAIT_KEYS})
            row.update(result.figures.as_dict())
            row.update(result.losses.as_dict())
            row['notes'] = list(result.notes)
            rows.append(row)
        return rows

    def as_dict(self, files: dict | None = None) -> dict:
        """The report as JSON-ready data; NaN (figure not available) becomes None."""
        return nan_to_none({
            'bag': str(self.bag), 'storage': self.storage,
            'start_time_ns': self.t0_ns, 'duration_s': self.end_s,
            'segmentation': self.segmentation, 'skip_periods': SKIP_PERIODS,
            'total_mass': self.total_mass, 'total_mass_source': self.total_mass_source,
            'c_t': self.c_t, 'c_t_source': self.c_t_source,
            'topics': self.topics, 'time_bases': self.time_bases,
            'align_clocks': self.align_clocks, 'clock_offsets_s': self.clock_offsets_s,
            'clock_shifts_s': self.clock_shifts_s,
            'segments': self.segment_dicts(), 'files': files or {},
            'warnings': list(self.warnings), 'recovery': self.recovery,
        })


def split_segments(series: BagSeries) -> list[Segment]:
    joints = series.joint_states
    if series.gait:
        return segments_from_gait_status(series.gait, int(joints.t_ns[0]), int(joints.t_ns[-1]))
    return segments_from_motion(joints.t_ns, joints.velocity)


def _tracking_inputs(series, t_ns, q, notes):
    """(mask of the samples to analyse, reference rad or None)."""
    everything = np.ones(len(t_ns), dtype=bool)
    if series.reference is None:
        return everything, None
    reference = series.reference.at(t_ns)
    valid = np.all(np.isfinite(reference), axis=1)
    if valid.all():
        return everything, reference
    first, last = np.flatnonzero(valid)[[0, -1]] if valid.any() else (0, -1)
    if valid.any() and valid[first:last + 1].all() and last - first >= 1:
        notes.append('analysed only where the trajectory reference exists')
        keep = np.zeros(len(t_ns), dtype=bool)
        keep[first:last + 1] = True
        return keep, reference
    notes.append('no trajectory reference throughout: no tracking error')
    return everything, None


def _reference_amplitude(reference) -> float | None:
    """rad, median over joints of half the reference's peak-to-peak swing."""
    amplitude = float(np.median(np.ptp(reference, axis=0))) / 2.0
    return amplitude if amplitude > 0 else None


def com_track(series: BagSeries, link_length: float):
    """(t_ns (K,), COM m (K, 2)) from /odom's base_link pose (REP-105) and the joint angles
    interpolated at the odometry stamps, with the description's kinematics."""
    odom, joints = series.odometry, series.joint_states
    q = np.column_stack([np.interp(odom.t_ns, joints.t_ns, column) for column in joints.position.T])
    com, _ = body_com_and_heading(np.column_stack([odom.xy, odom.heading]), q, link_length)
    return odom.t_ns, com


def segment_figures(series: BagSeries, segment: Segment, t0_ns: int, *, total_mass: float,
                    c_t: float, link_length: float, gravity: float) -> SegmentResult:
    joints = series.joint_states
    notes: list = []
    inside = (joints.t_ns >= segment.start_ns) & (joints.t_ns <= segment.end_ns)
    poses_end_ns = series.odometry.t_ns[-1] if series.odometry is not None else segment.end_ns
    if segment.start_ns < poses_end_ns < segment.end_ns - POSE_LAG_NOTED_NS:
        # The model odometry comes a period behind: the figures end where the poses do.
        inside &= joints.t_ns <= poses_end_ns
        notes.append(f'averaged up to the last pose, {(segment.end_ns - poses_end_ns) * 1e-9:.2f} '
                     's before the segment ends')
    t_ns = joints.t_ns[inside]
    q = joints.position[inside]
    keep, reference = _tracking_inputs(series, t_ns, q, notes)
    t = (t_ns[keep] - t0_ns) * 1e-9
    q = q[keep]
    if reference is not None:
        reference = reference[keep]
    period = segment.period_s
    amplitude = segment.joint_amplitude
    if segment.source != 'gait_status' and segment.enabled is not False and len(t) >= 3:
        period = detect_period(t, q)
        notes.append('gait period detected from the joint angles' if period
                     else 'no gait period detected: averaged over the whole segment')
        if reference is not None:
            amplitude = _reference_amplitude(reference)
    odometry = {}
    if series.odometry is not None:       # REP-105: the base_link pose
        odometry = dict(base_t=(series.odometry.t_ns - t0_ns) * 1e-9,
                        base_pose=np.column_stack([series.odometry.xy, series.odometry.heading]),
                        link_length=link_length)
    tracking = {}
    if reference is not None:
        tracking = dict(joint_reference=reference, joint_amplitude=amplitude)
    figures = energy_figures(
        t, joints.velocity[inside][keep], joints.effort[inside][keep], period_s=period,
        skip_periods=SKIP_PERIODS, total_mass=total_mass, c_t=c_t, gravity=gravity,
        joint_positions=q, **odometry, **tracking)
    if figures.duration_s > 0 and figures.periods_averaged == 0 and period:
        notes.append(f'shorter than {SKIP_PERIODS} + 1 gait periods: not a whole-period '
                     'average')
    losses = loss_figures(series, figures, t0_ns, notes)
    return SegmentResult(segment, figures, losses, tuple(notes))


def loss_figures(series: BagSeries, figures: EnergyFigures, t0_ns: int,
                 notes: list) -> LossFigures:
    """P_L, K_E, P_L/K_E over the figures' averaging window from the sim's energy
    integrals; all NaN without them (hardware bags) or an empty window."""
    if series.sim_ledger is None or not figures.duration_s > 0:
        return LossFigures()
    start_ns = t0_ns + int(round(figures.window_start_s * 1e9))
    means = series.sim_ledger.window_means(start_ns,
                                           start_ns + int(round(figures.duration_s * 1e9)))
    if means is None:
        notes.append("the sim's energy integrals do not cover the averaging window: "
                     'no P_L, K_E')
        return LossFigures()
    _, power_loss, kinetic_energy, covered_s = means
    if covered_s < (1 - WINDOW_COVER_RTOL) * figures.duration_s:
        notes.append(f'P_L and K_E over {covered_s:.2f} s of the {figures.duration_s:.2f} s '
                     "window (the sim's energy integrals cover only that)")
    ratio = power_loss / kinetic_energy if kinetic_energy > 0 else math.nan
    return LossFigures(power_loss, kinetic_energy, ratio)


def analyse(bag_path: str | Path, *, total_mass: float | None = None,
            c_t: float | None = None, align_clocks: bool = False) -> tuple[Report, BagSeries]:
    """Read the bag and compute every segment's figures; BagError on bad input.

    total_mass kg and c_t 1/s, when given, override the values the bag's
    diagnostics carry (the sim node's 'total_mass' and 'c_t' keys), which in
    turn override the description's total mass and default surface.
    align_clocks: shift header-stamped topics onto the joint-state clock by
    their receive-latency offset (:func:`snake_energy.bags.series.read_series`).
    """
    with BagReader(bag_path) as bag:
        series = read_series(bag, align_clocks=align_clocks)
        storage = bag.storage
        topics = {name: {'type': info.msgtype, 'messages': info.message_count}
                  for name, info in sorted(bag.topics.items())}
        recovery = bag.recovery
    warnings = tuple(series.warnings)
    if recovery is not None:
        # First: the other warnings are about what could be read.
        warnings = (f'unfinished bag (recorder killed?): {recovery.summary()}; '
                    f'`record --recover {bag_path}` repairs it in place',) + warnings
    description = load_description()
    mass, mass_source = _first_given((total_mass, 'option'), (series.total_mass, 'diagnostics'),
                                     (description.total_mass, 'description'))
    c_t_value, c_t_source = _first_given((c_t, 'option'), (series.c_t, 'diagnostics'),
                                         (description.surface().c_t,
                                          'description default surface'))
    joints = series.joint_states
    warnings += limit_warnings(joints, description.limits)
    t0 = int(joints.t_ns[0])
    segments = split_segments(series)
    results = tuple(segment_figures(series, s, t0, total_mass=mass, c_t=c_t_value,
                                    link_length=description.link.length, gravity=description.gravity)
                    for s in segments)
    report = Report(Path(bag_path), storage, t0, (int(joints.t_ns[-1]) - t0) * 1e-9, results,
                    segments[0].source, mass, mass_source, c_t_value, c_t_source, topics,
                    dict(series.time_bases), dict(series.clock_offsets_s),
                    dict(series.clock_shifts_s), series.align_clocks, warnings,
                    None if recovery is None else recovery.as_dict())
    return report, series


# /joint_states values beyond the description's limits by more than this fraction are
# flagged: the figures computed from them (P_in = sum tau*dq) describe no real robot.
LIMIT_TOLERANCE = 0.05


def limit_warnings(joints, limits) -> tuple[str, ...]:
    """One warning per /joint_states field (position rad, velocity rad/s, effort N*m) with
    finite samples beyond the description's joint limit (x 1 + LIMIT_TOLERANCE)."""
    out = []
    for field, limit, unit in (('position', limits.position, 'rad'),
                               ('velocity', limits.velocity, 'rad/s'),
                               ('effort', limits.torque, 'N*m')):
        values = np.abs(np.asarray(getattr(joints, field), float))
        values = values[np.isfinite(values)]
        beyond = values > limit * (1 + LIMIT_TOLERANCE)
        if beyond.any():
            worst = float(values.max())
            out.append(f'/joint_states {field}: {int(beyond.sum())} of {values.size} values '
                       f'beyond the joint limit {limit:g} {unit} (up to {worst:.4g} {unit}, '
                       f'{worst / limit:.3g}x): figures from them are not physical')
    return tuple(out)


def _first_given(*candidates):
    """The first (value, source) whose value is not None."""
    return next((value, source) for value, source in candidates if value is not None)


def default_output_dir(bag_path: str | Path) -> Path:
    """``<bag>_report`` next to the bag."""
    bag_path = Path(bag_path)
    return bag_path.with_name(bag_path.name + '_report')


def _write_csv(rows: list[dict], path: Path) -> None:
    scalar_keys = [k for k in rows[0] if k not in ('power_per_joint', 'notes')]
    n_joints = len(rows[0]['power_per_joint'])
    header = scalar_keys + [f'power_joint_{i + 1}' for i in range(n_joints)] + ['notes']
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in rows:
            writer.writerow([_csv_value(row[k]) for k in scalar_keys]
                            + [_csv_value(v) for v in row['power_per_joint']]
                            + ['; '.join(row['notes'])])


def _csv_value(value):
    return '' if value is None else value


def write_report(report: Report, series: BagSeries, output_dir: str | Path) -> dict:
    """Write the report files into output_dir; return {key: absolute path}.

    All files are written to a temporary directory beside output_dir and moved
    in only when all are done, so a failure leaves nothing half-written.
    """
    output_dir = Path(output_dir).absolute()
    if output_dir.exists() and not output_dir.is_dir():
        raise BagError(f'{output_dir}: exists and is not a directory')
    names = dict(FILE_NAMES)
    if series.odometry is None:
        del names['com_path_png']
    files = {key: str(output_dir / name) for key, name in names.items()}
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f'.{output_dir.name}.', dir=output_dir.parent))
    staging.chmod(0o755)   # mkdtemp's 0o700 would stick after the rename
    try:
        data = report.as_dict(files)
        (staging / names['json']).write_text(json.dumps(data, indent=2, allow_nan=False) + '\n')
        _write_csv(data['segments'], staging / names['csv'])
        if series.odometry is not None:
            plots.plot_com_path(com_track(series, load_description().link.length), report.results,
                                staging / names['com_path_png'])
        plots.plot_joint_angles(series, report.results, report.t0_ns,
                                staging / names['joint_angles_png'])
        plots.plot_joint_torques(series, report.results, report.t0_ns,
                                 staging / names['joint_torques_png'])
        plots.plot_power(series, report.results, report.t0_ns, staging / names['power_png'])
        if not output_dir.exists():
            staging.rename(output_dir)
        else:
            for name in names.values():
                os.replace(staging / name, output_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return files
