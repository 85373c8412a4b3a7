"""``ros2 run snake_sim simulate``: one rollout of the planar snake, averaged figures out.

A thin argparse front over :func:`snake_sim.core.rollout.simulate` (ROS-free).
Defaults come from the robot description (links, geometry, default surface)
and the paper's efficient gait (alpha 0.7, beta 0.8, gamma 0, omega 3.0).
With ``--json`` it prints one JSON object, SI units (non-finite values as null;
definitions in :mod:`snake_energy.core.figures`: ``speed`` is the net COM
displacement over the averaged whole periods / their duration, + toward the head);
``--trajectory FILE`` writes the time series (``.npz`` or ``.csv``, see
docs/dynamics.md). Bad options: a one-line error on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from snake_description.cli_types import finite_number, nan_to_none, positive_number
from snake_description.description import DescriptionError, load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT, SerpenoidParams

from .core.friction import FRICTION_KINDS, FrictionModel
from .core.model import SnakeModel
from .core.rollout import INTEGRATORS, MODES, simulate
from .core.servo import ServoModel

EXIT_USAGE = 2
JSON_KEYS = ('speed', 'heading_rate', 'turning_radius', 'power_in', 'power_positive', 'power_negative',
             'power_loss', 'kinetic_energy', 'loss_ratio', 'cost_of_transport', 'tow_efficiency',
             'tracking_error_rms', 'tracking_error_percent', 'energy_balance_residual',
             'energy_balance_residual_j', 'work_in', 'work_loss', 'periods_averaged', 'window_start',
             'window_end', 'wall_time', 'arc_speed')
_UNITS = {'speed': 'm/s', 'arc_speed': 'm/s', 'heading_rate': 'rad/s', 'turning_radius': 'm', 'power_in': 'W',
          'power_positive': 'W', 'power_negative': 'W', 'power_loss': 'W', 'kinetic_energy': 'J',
          'loss_ratio': '1/s', 'tracking_error_rms': 'rad', 'tracking_error_percent': '%',
          'energy_balance_residual_j': 'J', 'work_in': 'J', 'work_loss': 'J', 'window_start': 's',
          'window_end': 's', 'wall_time': 's'}
TRAJECTORY_SUFFIXES = ('.npz', '.csv')
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
# Geometry the model is meant for (m, kg, links); beyond, the figures overflow or the
# run never ends. Checked before anything is built.
LINK_LENGTH_RANGE_M = (1e-3, 10.0)
LINK_MASS_RANGE_KG = (1e-3, 1e3)
LINKS_RANGE = (2, 100)
# Run cost: steps x links^2 work units; the default run (20 s, dt 1e-3, 9 links,
# 1.6e6 units) takes ~0.9 s here, so the limit (~10 min) is MAX_WORK_UNITS.
SECONDS_PER_WORK_UNIT = 5.6e-7
MAX_WORK_UNITS = 1e9


class UsageError(Exception):
    """A bad option; reported as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog='simulate', description='Simulate the planar snake on a serpenoid gait and '
                'report speed, power and energy figures (SI units).')
    p.add_argument('--links', type=int, help='number of links n >= 2 (default: description)')
    p.add_argument('--link-length', type=positive_number, metavar='L', help='m (default: description)')
    p.add_argument('--link-mass', type=positive_number, metavar='M', help='kg (default: description)')
    p.add_argument('--surface', help='surface name from the description (default: its default)')
    p.add_argument('--ct', type=positive_number, metavar='C_T', help='1/s, tangential viscous coefficient')
    p.add_argument('--cn', type=positive_number, metavar='C_N', help='1/s, normal viscous coefficient')
    p.add_argument('--mu-t', type=positive_number, help='tangential Coulomb coefficient')
    p.add_argument('--mu-n', type=positive_number, help='normal Coulomb coefficient')
    p.add_argument('--alpha', type=finite_number, default=PAPER_EFFICIENT_GAIT.alpha,
                   help='rad (default 0.7)')
    p.add_argument('--beta', type=finite_number, default=PAPER_EFFICIENT_GAIT.beta,
                   help='rad (default 0.8)')
    p.add_argument('--gamma', type=finite_number, default=PAPER_EFFICIENT_GAIT.gamma,
                   help='rad (default 0)')
    p.add_argument('--omega', type=finite_number, default=PAPER_EFFICIENT_GAIT.omega,
                   help='rad/s (default 3.0)')
    p.add_argument('--duration', type=positive_number, default=20.0, metavar='T', help='s (default 20)')
    p.add_argument('--dt', type=positive_number, default=1e-3, help='s, fixed step / sample interval')
    p.add_argument('--mode', choices=MODES, default='kinematic')
    p.add_argument('--friction', choices=FRICTION_KINDS, default='viscous')
    p.add_argument('--paper-torque', action='store_true',
                   help="use the paper's printed friction torque C_N m L^2/3 (default: m L^2/12)")
    p.add_argument('--integrator', choices=INTEGRATORS, default='fixed')
    p.add_argument('--skip-periods', type=positive_number, default=2.0,
                   help='transient gait periods skipped before averaging (>= 2)')
    p.add_argument('--trajectory', type=Path, metavar='FILE', help='write the time series (.npz or .csv)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--allow-beyond-limits', action='store_true',
                   help="accept 2 alpha + |gamma| beyond the description's joint position limit")
    p.add_argument('--force', action='store_true',
                   help=f'run even if estimated beyond {MAX_WORK_UNITS:.0e} work units '
                        f'(~{MAX_WORK_UNITS * SECONDS_PER_WORK_UNIT / 60:.0f} min)')
    return p


def _in_range(option: str, value, low, high, unit: str) -> None:
    if value is not None and not low <= value <= high:
        unit = f' {unit}' if unit else ''
        raise UsageError(f'{option}: must be in [{low:g}, {high:g}]{unit}, got {value:g}')


def check_trajectory_output(path: Path) -> None:
    """Refuse an output that cannot be written, before the run (its results would be lost)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise UsageError(f'--trajectory: {path} is a directory')
        with open(path, 'ab'):
            pass
    except OSError as exc:
        raise UsageError(f'--trajectory: cannot write {path}: {exc.strerror or exc}') from None


def estimated_work(duration: float, dt: float, n_links: int) -> float:
    """Work units of a run (steps x links^2), see SECONDS_PER_WORK_UNIT."""
    return duration / dt * n_links ** 2


def _setup(args):
    if args.trajectory is not None and args.trajectory.suffix not in TRAJECTORY_SUFFIXES:
        raise UsageError(f'--trajectory: file must end in {" or ".join(TRAJECTORY_SUFFIXES)}')
    if args.links is not None and args.links < 2:
        raise UsageError(f'--links: must be >= 2, got {args.links}')
    _in_range('--links', args.links, *LINKS_RANGE, '')
    _in_range('--link-length', args.link_length, *LINK_LENGTH_RANGE_M, 'm')
    _in_range('--link-mass', args.link_mass, *LINK_MASS_RANGE_KG, 'kg')
    if args.dt > 0.05:
        raise UsageError(f'--dt: must be <= 0.05 s, got {args.dt}')
    if args.trajectory is not None:
        check_trajectory_output(args.trajectory)
    try:
        description = load_description().with_overrides(n_links=args.links, length=args.link_length,
                                                          mass=args.link_mass)
        surface = description.surface(args.surface)
        params = SerpenoidParams(alpha=args.alpha, beta=args.beta, gamma=args.gamma, omega=args.omega)
        friction = FrictionModel(
            c_t=args.ct if args.ct is not None else surface.c_t,
            c_n=args.cn if args.cn is not None else surface.c_n,
            mu_t=args.mu_t if args.mu_t is not None else surface.mu_t,
            mu_n=args.mu_n if args.mu_n is not None else surface.mu_n,
            kind=args.friction, paper_torque=args.paper_torque)
    except (DescriptionError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    limit = description.limits.position
    reach = 2 * params.alpha + abs(params.gamma)
    if reach > limit and not args.allow_beyond_limits:
        # The gait node's rule (snake_gait GaitSettings): the joints would hit their stops.
        raise UsageError(f'2*alpha + |gamma| = {reach:g} rad is beyond the joint limit '
                         f'{limit:g} rad (the gait node refuses it); --allow-beyond-limits '
                         f'to simulate it anyway')
    work = estimated_work(args.duration, args.dt, description.n_links)
    if work > MAX_WORK_UNITS and not args.force:
        raise UsageError(f'run estimated at {work:.3g} work units (~{_duration_text(work)}), '
                         f'beyond the limit {MAX_WORK_UNITS:.0e}: shorten --duration, raise '
                         f'--dt, fewer --links, or --force')
    return description, params, friction


def _duration_text(work: float) -> str:
    seconds = work * SECONDS_PER_WORK_UNIT
    for unit, size in (('years', 3.15e7), ('days', 86400.0), ('h', 3600.0), ('min', 60.0)):
        if seconds >= size:
            return f'{seconds / size:.3g} {unit}'
    return f'{seconds:.3g} s'


def diverged(summary: dict) -> bool:
    """The run's averaged figures are not finite: the integration blew up."""
    return not all(isinstance(summary.get(k), (int, float)) and math.isfinite(summary[k])
                   for k in ('speed', 'power_in'))


def write_trajectory(path: Path, trajectory: dict) -> None:
    """NPZ: one array per key. CSV: one row per sample; vector series become columns
    ``<key>_<joint index from 1>``; a header line names the columns."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == '.npz':
        np.savez(path, **trajectory)
        return
    names, columns = [], []
    for key, value in trajectory.items():
        value = np.asarray(value)
        if value.ndim == 1:
            names.append(key)
            columns.append(value)
        else:
            names += [f'{key}_{i + 1}' for i in range(value.shape[1])]
            columns += list(value.T)
    np.savetxt(path, np.column_stack(columns), delimiter=',', header=','.join(names), comments='',
               fmt='%.10g')


def main(argv=None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print('simulate: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(argv) -> int:
    try:
        args = build_parser().parse_args(argv)
        description, params, friction = _setup(args)
        result = simulate(SnakeModel.from_description(description), friction, params,
                          duration=args.duration, dt=args.dt, mode=args.mode,
                          servo=ServoModel.from_description(description), integrator=args.integrator,
                          skip_periods=args.skip_periods, record=args.trajectory is not None)
    except UsageError as exc:
        print(f'simulate: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:
        print(f'simulate: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except (FloatingPointError, RuntimeError, OverflowError) as exc:
        print(f'simulate: failed: {exc}', file=sys.stderr)
        return EXIT_FAILED
    if diverged(result.summary):
        print(f'simulate: failed: {args.mode} simulation diverged (speed and power not '
              f'finite); reduce --dt, --omega or the friction coefficients', file=sys.stderr)
        return EXIT_FAILED
    figures = dict(result.summary, wall_time=result.wall_time)
    if args.trajectory is not None:
        write_trajectory(args.trajectory, result.trajectory)
    if args.json:
        print(json.dumps({key: nan_to_none(figures[key]) for key in JSON_KEYS}))
    else:
        for key in JSON_KEYS:
            value = figures[key]
            text = f'{value:.6g}' if isinstance(value, float) else str(value)
            print(f'{key:26s} {text} {_UNITS.get(key, "")}'.rstrip())
    return 0


if __name__ == '__main__':
    sys.exit(main())
