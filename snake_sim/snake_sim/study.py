"""``ros2 run snake_sim study``: the paper's Section 3 energy study, redone with the dynamics core.

Subcommands (each writes JSON + CSV + PNG into ``--output``, default
``out/study/<subcommand>``, and prints a short table):

  table2     the paper's Table 2 setting, ours beside the paper's numbers
  figure4    speed and energy against omega for several shapes
  figure5    optimal alpha against C_T/C_N and optimal beta against n
  figure6    efficient versus badly tuned gait on the circular path
  optimize   least-power (alpha, beta, omega) at a target speed (--json: one object)
  gait-map   regenerate snake_gait's gait map (the data file the gait node reads)
  tuner-path the gait tuner's run (from a bag's /gait_tuner/history) over the model's
             power map at the target speed: power and speed per trial, path in (alpha, beta)

Rollouts are cached under ``--cache`` (default ``out/cache``), batched and run on
all cores, or on a Dask cluster with ``--scheduler tcp://host:port``.
Bad options: one-line error, exit code 2.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import matplotlib.colors
import numpy as np
import yaml

from snake_description.cli_types import positive_number
from snake_description.description import DescriptionError, load_description
from snake_energy.bags import BagError
from snake_energy.bags.tuner_history import TunerHistoryError, read_tuner_history
from snake_energy.core.figures import cost_of_transport

from .study_core import output, studies
from .study_core.cache import DEFAULT_CACHE_DIR, NullCache, ResultCache
from .study_core.cases import RolloutCase
from .study_core.optimize import OBJECTIVES, Bounds, SpeedOutOfReach, optimize_gait
from .study_core.runner import ParallelMap
from .study_core.sweeps import Evaluator, EvaluatorFactory
from .study_core.tuner_path import power_map

SUBCOMMANDS = ('table2', 'figure4', 'figure5', 'figure6', 'optimize', 'gait-map', 'tuner-path')
# These model the description's robot (its link count); the paper's figures use n = 8.
ROBOT_COMMANDS = ('optimize', 'gait-map', 'tuner-path')


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        sys.stderr.write(f'study: error: {message}\n')
        raise SystemExit(2)


def _list(kind):
    def parse(text):
        try:
            values = [kind(v) for v in text.split(',') if v]
        except ValueError:
            raise argparse.ArgumentTypeError(f'not a comma-separated list of numbers: {text!r}') from None
        if not values or any(not (math.isfinite(v) and v > 0) for v in values):
            raise argparse.ArgumentTypeError(f'values must be > 0: {text!r}')
        return values
    return parse


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--output', help='output folder (default out/study/<subcommand>)')
    common.add_argument('--cache', default=str(DEFAULT_CACHE_DIR), help='cache folder')
    common.add_argument('--no-cache', action='store_true', help='recompute everything')
    common.add_argument('--scheduler', help='Dask scheduler address tcp://host:port')
    common.add_argument('--workers', type=int, help='local processes (default: all cores)')
    common.add_argument('--quiet', action='store_true', help='no progress bars')
    common.add_argument('--links', type=int, help='number of links n (default per subcommand)')
    common.add_argument('--link-length', type=positive_number, help='m')
    common.add_argument('--link-mass', type=positive_number, help='kg')
    common.add_argument('--ct', type=positive_number, help='C_T, 1/s')
    common.add_argument('--cn', type=positive_number, help='C_N, 1/s')
    common.add_argument('--mode', choices=('servo', 'kinematic'), default='servo')
    common.add_argument('--dt', type=positive_number, default=1e-3, help='s, fixed step')
    common.add_argument('--periods', type=int, default=2, help='whole periods averaged')
    parser = _Parser(prog='study', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    sub.add_parser('table2', parents=[common], help='the paper Table 2 setting')
    f4 = sub.add_parser('figure4', parents=[common], help='speed and energy against omega')
    f4.add_argument('--omegas', type=_list(float), default=[0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0])
    f5 = sub.add_parser('figure5', parents=[common], help='optimal alpha vs C_T/C_N, beta vs n')
    f5.add_argument('--ratios', type=_list(float), default=[0.02, 0.05, 0.1, 0.2, 0.5])
    f5.add_argument('--link-counts', type=_list(int), default=[4, 6, 8, 12, 16])
    f5.add_argument('--omega', type=positive_number, default=2.0, help='rad/s of the shape search')
    sub.add_parser('figure6', parents=[common], help='efficient vs badly tuned circular gait')
    opt = sub.add_parser('optimize', parents=[common], help='least-power gait at a speed')
    opt.add_argument('--speed', type=positive_number, required=True, help='m/s target mean speed')
    opt.add_argument('--objective', choices=OBJECTIVES, default='power')
    opt.add_argument('--json', action='store_true', help='print one JSON object')
    gm = sub.add_parser('gait-map', parents=[common], help='regenerate the gait map file')
    gm.add_argument('--ratios', type=_list(float), default=[0.01, 0.02, 0.05, 0.1, 0.2, 0.5])
    gm.add_argument('--omegas', type=_list(float), default=[0.5, 1.0, 2.0, 3.0, 4.0])
    gm.add_argument('--map-file', help='where to write the map (default: snake_gait config)')
    tp = sub.add_parser('tuner-path', parents=[common],
                        help="the gait tuner's run over the model's power map")
    tp.add_argument('--bag', required=True, help='a bag with /gait_tuner/history (record)')
    tp.add_argument('--speed', type=positive_number,
                    help='m/s, the tuner\'s target speed (default: the median measured speed)')
    tp.add_argument('--grid', type=int, default=9, help='map points per axis (>= 2)')
    tp.add_argument('--omega', type=positive_number,
                    help='rad/s of the map\'s rollouts (default: the best trial\'s, which '
                         'holds the target speed; the map scales each rollout to the speed '
                         'by (V/V_rollout)^2, exact only near that omega)')
    return parser


def _base_case(args, description, default_links: int) -> RolloutCase:
    surface = description.surface()
    n = args.links if args.links is not None else default_links
    if n < 2:
        raise ValueError(f'--links must be >= 2, got {n}')
    if args.periods < 1:
        raise ValueError(f'--periods must be >= 1, got {args.periods}')
    return RolloutCase(n_links=n, link_length=args.link_length or description.link.length,
                       link_mass=args.link_mass or description.link.mass,
                       c_t=args.ct or surface.c_t, c_n=args.cn or surface.c_n,
                       mu_t=surface.mu_t, mu_n=surface.mu_n, alpha=0.7, beta=0.8, gamma=0.0,
                       omega=1.0, mode=args.mode, dt=args.dt, periods=args.periods)


class StudyInputError(ValueError):
    """An option value found unusable once the study started (one line, exit 2)."""


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error(f'--workers must be >= 1, got {args.workers}')
    if args.scheduler and not args.scheduler.startswith(('tcp://', 'tls://', 'inproc://')):
        parser.error(f'--scheduler must look like tcp://host:port, got {args.scheduler!r}')
    try:
        description = load_description()
        default_links = description.n_links if args.command in ROBOT_COMMANDS else 8
        base = _base_case(args, description, default_links)
    except (ValueError, DescriptionError) as error:
        parser.error(str(error))
    folder = args.output or f'out/study/{args.command}'
    cache_root = None if args.no_cache else args.cache
    cache = ResultCache(cache_root) if cache_root else NullCache()
    started = time.perf_counter()
    with ParallelMap(workers=args.workers, scheduler=args.scheduler,
                     progress=not args.quiet) as pmap:
        evaluate = Evaluator(pmap, cache=cache)
        factory = EvaluatorFactory(cache_root)
        runner = _COMMANDS[args.command]
        try:
            text = runner(args, description, base, evaluate, pmap, factory, folder)
        except StudyInputError as error:
            print(f'study: error: {error}', file=sys.stderr)
            return 2
    wall = time.perf_counter() - started
    if text:
        print(text)
    if not getattr(args, 'json', False):
        print(f'wall time {wall:.1f} s on {pmap.where}; {evaluate.rollouts_run} rollouts run, '
              f'{cache.hits} cached; output in {folder}')
    return 0


def _table2(args, description, base, evaluate, pmap, factory, folder):
    rows, meta = studies.table2(evaluate, base)
    meta.update(case=dataclasses.asdict(base))
    output.write_results(folder, 'table2', rows, meta, _plot_table2)
    return output.format_table(rows, ['model', 'omega', 'tracking_error_percent',
                                      'paper_tracking_error_percent', 'kinetic_energy',
                                      'paper_kinetic_energy', 'power_loss', 'paper_power_loss',
                                      'loss_ratio', 'paper_percent_power_loss', 'paper_style_efficiency',
                                      'paper_efficiency', 'power_in',
                                      'cost_of_transport', 'tow_efficiency', 'speed'])


def _figure4(args, description, base, evaluate, pmap, factory, folder):
    rows, meta = studies.figure4(evaluate, base, args.omegas)
    meta.update(case=dataclasses.asdict(base))
    output.write_results(folder, 'figure4', rows, meta, _plot_figure4)
    lines = [f'{name}: V = {v["k_fit"]:.4g} m/rad * omega (R^2 {v["r_squared"]:.5f}); V/omega '
             f'{v["speed_per_omega_at_lowest_omega"]:.4g} -> {v["speed_per_omega_at_highest_omega"]:.4g} '
             f'm/rad, within 1 % / 5 % up to omega {v["max_omega_within_1_percent"]:g} / '
             f'{v["max_omega_within_5_percent"]:g} rad/s; P_in, P_L, K_E ~ omega^'
             f'{v["power_in_exponent"]:.2f}, {v["power_loss_exponent"]:.2f}, '
             f'{v["kinetic_energy_exponent"]:.2f}' for name, v in meta['linearity'].items()]
    return output.format_table(rows[::max(1, len(rows) // 12)],
                               ['profile', 'omega', 'speed', 'power_in', 'power_loss', 'kinetic_energy']) + \
        '\n' + '\n'.join(lines)


def _figure5(args, description, base, evaluate, pmap, factory, folder):
    bounds = Bounds.from_description(description)
    rows, meta = studies.figure5(pmap, factory, base, args.ratios, args.link_counts, omega=args.omega,
                                 bounds=bounds)
    meta.update(case=dataclasses.asdict(base))
    output.write_results(folder, 'figure5', rows, meta, _plot_figure5)
    return output.format_table(rows, ['sweep', 'ratio', 'n_links', 'alpha', 'beta', 'speed',
                                      'power_in']) + f'\ntrends (+1 increasing, -1 decreasing): ' \
                                                     f'{meta["trends"]}; {meta["rollouts_run"]} ' \
                                                     f'rollouts run by the optimisations'


def _figure6(args, description, base, evaluate, pmap, factory, folder):
    from snake_gait.core import PAPER_EFFICIENT_GAIT, PAPER_FIG3_GAIT
    gamma = PAPER_FIG3_GAIT.gamma
    gaits = {'efficient': dataclasses.replace(PAPER_EFFICIENT_GAIT, gamma=gamma),
             'badly tuned': PAPER_FIG3_GAIT}
    duration = 8 * 2 * math.pi / 2.5
    results = studies.figure6(base, gaits, duration)
    rows = [{'gait': name, 'alpha': gaits[name].alpha, 'beta': gaits[name].beta,
             'gamma': gaits[name].gamma, 'omega': gaits[name].omega,
             **{k: s[k] for k in ('speed', 'arc_speed', 'heading_rate', 'turning_radius', 'power_in',
                                  'tracking_error_percent')},
             # On a circle the net displacement is a chord: the cost per distance travelled
             # uses the speed along the path.
             'cost_of_transport_along_path': cost_of_transport(s['power_in'], base.total_mass,
                                                               s['arc_speed'], description.gravity)}
            for name, (s, _) in results.items()]
    trajectories = {name: {k: np.asarray(v)[::20].tolist() for k, v in t.items()
                           if k in ('t', 'com_x', 'com_y', 'joint_positions', 'joint_reference')}
                    for name, (_, t) in results.items()}
    output.write_results(folder, 'figure6', rows, {'case': dataclasses.asdict(base),
                                                   'trajectories': trajectories}, _plot_figure6)
    return output.format_table(rows, ['gait', 'omega', 'arc_speed', 'speed', 'turning_radius', 'power_in',
                                      'cost_of_transport_along_path', 'tracking_error_percent'])


def _optimize(args, description, base, evaluate, pmap, factory, folder):
    bounds = Bounds.from_description(description)
    try:
        result = optimize_gait(evaluate, base, args.speed, objective=args.objective,
                               bounds=bounds)
    except SpeedOutOfReach as error:
        raise StudyInputError(f'--speed: {error}') from None
    record = {**result.as_dict(), 'speed_target': args.speed}
    output.write_results(folder, 'optimize', [record], {'case': dataclasses.asdict(base)}, None)
    if args.json:
        return json.dumps(record)
    b = result.baseline
    return (f'optimum at {args.speed:g} m/s: alpha {result.alpha:.4f} rad, beta {result.beta:.4f} rad, '
            f'omega {result.omega:.4f} rad/s ({result.message})\n'
            f'  P_in {result.figures["power_in"]:.4g} W, cost of transport '
            f'{result.figures["cost_of_transport"]:.4g}, speed {result.figures["speed"]:.4g} m/s\n'
            f'  paper gait (0.7, 0.8) at omega {b.omega:.4f} rad/s: P_in {b.figures["power_in"]:.4g} W'
            f' -> saving {100 * result.saving:.1f} %')


def _gait_map(args, description, base, evaluate, pmap, factory, folder):
    from snake_gait.core.gait_map import DEFAULT_MAP_PATH, GaitMap, map_document
    bounds = Bounds.from_description(description)
    entries = studies.gait_map_entries(pmap, factory, base, args.ratios, args.omegas,
                                       bounds=bounds, evaluate=evaluate)
    command = ' '.join(['study gait-map'] + (sys.argv[2:] if len(sys.argv) > 2 else []))
    document = map_document(base.n_links, base.link_length, base.link_mass, entries,
                            generated_by=command, c_n=base.c_n,
                            notes=f'{base.mode} mode, C_N = {base.c_n} 1/s, C_T = ratio * C_N, '
                                  f'shape optimised at omega 2 rad/s (J = P_in/V^2), dt {base.dt} s')
    GaitMap.from_mapping(document)       # check before writing
    target = args.map_file or DEFAULT_MAP_PATH
    with open(target, 'w') as stream:
        stream.write('# Generated by `study gait-map` (snake_sim); do not edit by hand.\n')
        yaml.safe_dump(document, stream, sort_keys=False)
    rows = [{'ratio': e.ratio, 'alpha': e.alpha, 'beta': e.beta,
             **{f'speed_at_{w:g}': v for w, v in zip(e.omega, e.speed)}} for e in entries]
    output.write_results(folder, 'gait_map', rows, {'map_file': str(target)}, _plot_gait_map)
    return output.format_table(rows, list(rows[0])) + f'\nmap written to {target}'


def _tuner_path(args, description, base, evaluate, pmap, factory, folder):
    from snake_gait.core.tuner import TunerBounds
    if args.grid < 2:
        raise StudyInputError(f'--grid must be >= 2, got {args.grid}')
    try:
        trials = read_tuner_history(args.bag)
    except (TunerHistoryError, BagError) as error:
        raise StudyInputError(f'--bag: {error}') from None
    speed = args.speed or float(np.median([t['speed'] for t in trials]))
    best = min(range(len(trials)), key=lambda k: trials[k]['cost'])
    omega = args.omega or trials[best]['omega']
    # The tuner's default trust region, widened to every gait the run tried.
    region = TunerBounds()
    alphas = np.linspace(min(region.alpha[0], *(t['alpha'] for t in trials)),
                         max(region.alpha[1], *(t['alpha'] for t in trials)), args.grid)
    betas = np.linspace(min(region.beta[0], *(t['beta'] for t in trials)),
                        max(region.beta[1], *(t['beta'] for t in trials)), args.grid)
    landscape = power_map(evaluate, base, speed, alphas, betas, omega)
    rows = [{'trial': k + 1, **t, 'model_power_at_speed': landscape.at(t['alpha'], t['beta']),
             'best_so_far_cost': min(u['cost'] for u in trials[:k + 1])}
            for k, t in enumerate(trials)]
    least = landscape.least
    meta = {'case': dataclasses.asdict(base), 'bag': str(args.bag), 'target_speed': speed,
            'map': {'alphas': landscape.alphas, 'betas': landscape.betas,
                    'power_at_speed': landscape.power, 'omega': landscape.omega},
            'map_least': {'alpha': least[0], 'beta': least[1], 'power_at_speed': least[2]},
            'best_trial': best + 1}
    output.write_results(folder, 'tuner_path', rows, meta, _plot_tuner_path)
    return (output.format_table(rows[::max(1, len(rows) // 12)],
                                ['trial', 'alpha', 'beta', 'omega', 'power_in', 'speed', 'cost',
                                 'model_power_at_speed']) +
            f'\nbest trial {best + 1}: alpha {trials[best]["alpha"]:.4f} beta '
            f'{trials[best]["beta"]:.4f} omega {trials[best]["omega"]:.4f}, P_in '
            f'{trials[best]["power_in"]:.4g} W at {trials[best]["speed"]:.4g} m/s; the map\'s '
            f'least on its {args.grid}x{args.grid} grid: alpha {least[0]:.3f} beta {least[1]:.3f}, '
            f'{least[2]:.4g} W at {speed:.4g} m/s')


_COMMANDS = {'table2': _table2, 'figure4': _figure4, 'figure5': _figure5, 'figure6': _figure6,
             'optimize': _optimize, 'gait-map': _gait_map, 'tuner-path': _tuner_path}


def _plot_table2(figure, rows, meta):
    ours = [r for r in rows if r['model'] == 'ours']
    omegas = [r['omega'] for r in ours]
    for i, (key, label) in enumerate((('kinetic_energy', 'K_E [J]'), ('power_loss', 'P_L [W]'),
                                      ('loss_ratio', 'P_L/K_E [1/s]'))):
        axis = figure.add_subplot(1, 3, i + 1)
        axis.plot(omegas, [r[key] for r in ours], 'o-', label='ours')
        paper_key = {'loss_ratio': 'percent_power_loss'}.get(key, key)
        scale = 0.01 if key == 'loss_ratio' else 1.0
        axis.plot(omegas, [r.get(f'paper_{paper_key}', math.nan) * scale for r in ours], 's--',
                  label='paper')
        axis.set_xlabel('omega [rad/s]')
        axis.set_ylabel(label)
        axis.legend()


def _plot_figure4(figure, rows, meta):
    for i, (key, label) in enumerate((('speed', 'V_cm [m/s]'), ('power_in', 'P_in [W]'),
                                      ('kinetic_energy', 'K_E [J]'))):
        axis = figure.add_subplot(1, 3, i + 1)
        for name in dict.fromkeys(r['profile'] for r in rows):
            mine = [r for r in rows if r['profile'] == name]
            axis.plot([r['omega'] for r in mine], [r[key] for r in mine], 'o-', label=name)
        axis.set_xlabel('omega [rad/s]')
        axis.set_ylabel(label)
    axis.legend(fontsize=7)


def _plot_figure5(figure, rows, meta):
    ratio = [r for r in rows if r['sweep'] == 'ratio']
    links = [r for r in rows if r['sweep'] == 'links']
    axis = figure.add_subplot(1, 2, 1)
    axis.semilogx([r['ratio'] for r in ratio], [r['alpha'] for r in ratio], 'o-')
    axis.set_xlabel('C_T/C_N')
    axis.set_ylabel('optimal alpha [rad]')
    axis = figure.add_subplot(1, 2, 2)
    axis.plot([r['n_links'] for r in links], [r['beta'] for r in links], 'o-')
    axis.set_xlabel('n (links)')
    axis.set_ylabel('optimal beta [rad]')


def _plot_figure6(figure, rows, meta):
    trajectories = meta['trajectories']
    for i, (name, t) in enumerate(trajectories.items()):
        axis = figure.add_subplot(2, 2, i + 1)
        axis.plot(t['com_x'], t['com_y'])
        axis.set_aspect('equal', 'datalim')
        axis.set_title(f'{name}: COM path [m]')
        axis = figure.add_subplot(2, 2, i + 3)
        q, q_ref = np.asarray(t['joint_positions']), np.asarray(t['joint_reference'])
        axis.plot(t['t'], q[:, 0], label='joint 1')
        axis.plot(t['t'], q_ref[:, 0], '--', label='reference')
        axis.set_xlabel('t [s]')
        axis.set_ylabel('rad')
        axis.legend(fontsize=7)


def _plot_gait_map(figure, rows, meta):
    axis = figure.add_subplot(1, 2, 1)
    axis.semilogx([r['ratio'] for r in rows], [r['alpha'] for r in rows], 'o-', label='alpha')
    axis.semilogx([r['ratio'] for r in rows], [r['beta'] for r in rows], 's-', label='beta')
    axis.set_xlabel('C_T/C_N')
    axis.legend()
    axis = figure.add_subplot(1, 2, 2)
    for r in rows:
        keys = [k for k in r if k.startswith('speed_at_')]
        axis.plot([float(k[9:]) for k in keys], [r[k] for k in keys], 'o-', label=f'{r["ratio"]:g}')
    axis.set_xlabel('omega [rad/s]')
    axis.set_ylabel('V_cm [m/s]')
    axis.legend(fontsize=7)


def _plot_tuner_path(figure, rows, meta):
    grid = meta['map']
    axis = figure.add_subplot(1, 2, 1)
    power = np.asarray(grid['power_at_speed'], float)
    finite = np.isfinite(power)
    levels = np.geomspace(power[finite].min(), power[finite].max(), 15) if finite.sum() > 1 \
        else None
    contours = axis.contourf(grid['betas'], grid['alphas'], np.where(finite, power, np.nan),
                             levels=levels, norm=matplotlib.colors.LogNorm(), cmap='viridis')
    figure.colorbar(contours, ax=axis, ticks=None if levels is None else levels[::2],
                    format='%.3g', label=f'model P_in at {meta["target_speed"]:.3g} m/s [W]')
    axis.plot([r['beta'] for r in rows], [r['alpha'] for r in rows], '.-', color='white', lw=0.8)
    axis.plot(rows[0]['beta'], rows[0]['alpha'], 'o', color='orange', label='first trial',
              clip_on=False)
    best = rows[meta['best_trial'] - 1]
    axis.plot(best['beta'], best['alpha'], '*', ms=14, color='red', label='best trial',
              clip_on=False)
    least = meta['map_least']
    axis.plot(least['beta'], least['alpha'], 'x', ms=10, color='black', label="map's least",
              clip_on=False)
    axis.set_xlabel('beta [rad]')
    axis.set_ylabel('alpha [rad]')
    axis.legend(fontsize=7)
    trials = [r['trial'] for r in rows]
    axis = figure.add_subplot(2, 2, 2)
    # The tuner's cost is the measured P_in scaled to the target speed: the map's quantity.
    axis.plot(trials, [r['cost'] for r in rows], 'o-', label='measured, at the target speed')
    axis.plot(trials, [r['best_so_far_cost'] for r in rows], '--', label='best so far')
    axis.plot(trials, [r['model_power_at_speed'] for r in rows], 's:', ms=3,
              label='model, at the target speed')
    axis.plot(trials, [r['power_in'] for r in rows], '.', color='gray',
              label='measured, at the measured speed')
    axis.set_yscale('log')
    axis.set_ylabel('P_in [W]')
    axis.legend(fontsize=7)
    axis = figure.add_subplot(2, 2, 4)
    axis.plot(trials, [r['speed'] for r in rows], 'o-')
    axis.axhline(meta['target_speed'], color='gray', ls='--')
    axis.set_xlabel('trial')
    axis.set_ylabel('measured speed [m/s]')


if __name__ == '__main__':
    sys.exit(main())
