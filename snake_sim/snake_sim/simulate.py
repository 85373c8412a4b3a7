"""``ros2 run snake_sim simulate``: one rollout of the planar snake, averaged figures out.

A thin argparse front over :func:`snake_sim.core.rollout.simulate` (ROS-free).
Defaults come from the robot description (links, geometry, default surface)
and the paper's efficient gait (alpha 0.7, beta 0.8, gamma 0, omega 3.0).
With ``--json`` it prints one JSON object, SI units (non-finite values as null);
``--trajectory FILE`` writes the time series (``.npz`` or ``.csv``, see
docs/dynamics.md). Bad options: a one-line error on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from snake_description.description import DescriptionError, load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT, SerpenoidParams

from .cli_types import finite_number, nan_to_none, positive_number
from .core.friction import FRICTION_KINDS, FrictionModel
from .core.model import SnakeModel
from .core.rollout import INTEGRATORS, MODES, simulate
from .core.servo import ServoModel

EXIT_USAGE = 2
JSON_KEYS = ('speed', 'heading_rate', 'turning_radius', 'power_in', 'power_positive', 'power_negative',
             'power_loss', 'kinetic_energy', 'loss_ratio', 'cost_of_transport', 'tow_efficiency',
             'tracking_error_rms', 'tracking_error_percent', 'energy_balance_residual',
             'energy_balance_residual_j', 'work_in', 'work_loss', 'periods_averaged', 'window_start',
             'window_end', 'wall_time')
_UNITS = {'speed': 'm/s', 'heading_rate': 'rad/s', 'turning_radius': 'm', 'power_in': 'W',
          'power_positive': 'W', 'power_negative': 'W', 'power_loss': 'W', 'kinetic_energy': 'J',
          'loss_ratio': '1/s', 'tracking_error_rms': 'rad', 'tracking_error_percent': '%',
          'energy_balance_residual_j': 'J', 'work_in': 'J', 'work_loss': 'J', 'window_start': 's',
          'window_end': 's', 'wall_time': 's'}
TRAJECTORY_SUFFIXES = ('.npz', '.csv')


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
    return p


def _setup(args):
    if args.trajectory is not None and args.trajectory.suffix not in TRAJECTORY_SUFFIXES:
        raise UsageError(f'--trajectory: file must end in {" or ".join(TRAJECTORY_SUFFIXES)}')
    if args.links is not None and args.links < 2:
        raise UsageError(f'--links: must be >= 2, got {args.links}')
    if args.dt > 0.05:
        raise UsageError(f'--dt: must be <= 0.05 s, got {args.dt}')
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
    return description, params, friction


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
    except (FloatingPointError, RuntimeError) as exc:
        print(f'simulate: failed: {exc}', file=sys.stderr)
        return 1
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
