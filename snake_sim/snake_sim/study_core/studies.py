"""The study's experiments as functions: each returns rows (list of dicts, SI units) and metadata.

``evaluate`` is an :class:`~.sweeps.Evaluator` (cached, batched, parallel);
``base`` a :class:`RolloutCase` carrying the robot, ground and stepping.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_gait.core import PAPER_EFFICIENT_GAIT, PAPER_FIG3_GAIT
from snake_gait.core.gait_map import MapEntry

from .cases import RolloutCase
from .optimize import DEFAULT_BOUNDS, Bounds, optimal_shape
from .runner import ParallelMap

# The paper's Table 2 (C_T/C_N = 0.1, n = 8, m = 0.4 kg, its efficient gait).
PAPER_TABLE2 = {
    'omega': (0.25, 1.04, 2.5, 3.0),
    'tracking_error_percent': (0.59, 0.98, 1.15, 2.2),
    'kinetic_energy': (0.022, 0.48, 1.68, 2.45),
    'power_loss': (9.2e-4, 0.077, 0.40, 0.72),
    'percent_power_loss': (4.11, 5.75, 23.80, 29.38),
    'efficiency': (0.95, 0.83, 0.76, 0.70),
}
TABLE2_KEYS = ('tracking_error_percent', 'kinetic_energy', 'power_loss', 'loss_ratio',
               'power_in', 'cost_of_transport', 'tow_efficiency', 'speed',
               'energy_balance_residual')
FIGURE4_PROFILES = {
    'paper efficient (0.7, 0.8)': (PAPER_EFFICIENT_GAIT.alpha, PAPER_EFFICIENT_GAIT.beta),
    'paper fig3 (0.5, 1.1)': (PAPER_FIG3_GAIT.alpha, PAPER_FIG3_GAIT.beta),
    'small (0.3, 0.9)': (0.3, 0.9),
    'long wave (0.5, 0.5)': (0.5, 0.5),
}


def table2(evaluate, base: RolloutCase, omegas=PAPER_TABLE2['omega']) -> tuple[list, dict]:
    """The paper's Table 2 setting, ours, with the stated (corrected) friction and the paper's torque."""
    rows = []
    variants = {'ours': base, 'paper_torque': dataclasses.replace(base, paper_torque=True)}
    cases = [(name, variant.with_gait(alpha=PAPER_EFFICIENT_GAIT.alpha,
                                      beta=PAPER_EFFICIENT_GAIT.beta, gamma=0.0, omega=w))
             for name, variant in variants.items() for w in omegas]
    figures = evaluate([case for _, case in cases], desc='table2')
    for (name, case), fig in zip(cases, figures):
        row = {'model': name, 'omega': case.omega}
        row.update({key: fig[key] for key in TABLE2_KEYS if key in fig})
        row['paper_style_efficiency'] = 1.0 - fig['loss_ratio']   # the paper's 1 - P_L/K_E
        if case.omega in PAPER_TABLE2['omega']:
            index = PAPER_TABLE2['omega'].index(case.omega)
            row.update({f'paper_{key}': values[index] for key, values in PAPER_TABLE2.items()
                        if key != 'omega'})
        rows.append(row)
    meta = {'lower_bound_loss_ratio': 2.0 * min(base.c_t, base.c_n),
            'note': 'loss_ratio = P_L/K_E in 1/s; for viscous friction it is >= 2*C_T '
                    '(every unit of kinetic energy of a link loses at least 2*C_T per second).'}
    return rows, meta


def figure4(evaluate, base: RolloutCase, omegas, profiles=FIGURE4_PROFILES) -> tuple[list, dict]:
    """Speed and energy against omega for several shapes; how proportional V_cm is to omega."""
    cases = [(name, base.with_gait(alpha=a, beta=b, gamma=0.0, omega=float(w)))
             for name, (a, b) in profiles.items() for w in omegas]
    figures = evaluate([case for _, case in cases], desc='figure4')
    rows = [{'profile': name, 'alpha': c.alpha, 'beta': c.beta, 'omega': c.omega,
             'speed': f['speed'], 'power_in': f['power_in'], 'power_loss': f['power_loss'],
             'kinetic_energy': f['kinetic_energy'], 'tracking_error_percent': f['tracking_error_percent'],
             'speed_per_omega': f['speed'] / c.omega} for (name, c), f in zip(cases, figures)]
    linearity = {name: proportionality([r for r in rows if r['profile'] == name]) for name in profiles}
    return rows, {'linearity': linearity}


def proportionality(rows) -> dict:
    """How well V_cm = k*omega (and P ~ omega^p) describes one profile's rows, sorted by omega.

    k_fit: m/rad, least squares through the origin; r_squared: 1 - SS_res/SS_tot (about
    the mean); max_omega_within_*: rad/s, the largest omega up to which every V/omega
    stays within 1 % / 5 % of its value at the lowest omega (nearest the inertia-free
    limit); *_exponent: log-log least-squares slope of P_in, P_L and K_E against omega.
    """
    rows = sorted(rows, key=lambda r: r['omega'])
    omega = np.array([r['omega'] for r in rows])
    speed = np.array([r['speed'] for r in rows])
    k = float(omega @ speed / (omega @ omega))
    r_squared = 1.0 - np.sum((speed - k * omega) ** 2) / np.sum((speed - speed.mean()) ** 2)
    deviation = np.abs(speed / omega / (speed[0] / omega[0]) - 1.0)

    def up_to(tolerance):
        outside = np.nonzero(deviation > tolerance)[0]
        return float(omega[outside[0] - 1] if len(outside) else omega[-1])

    def exponent(key):
        return float(np.polyfit(np.log(omega), np.log([r[key] for r in rows]), 1)[0])

    return {'k_fit': k, 'r_squared': float(r_squared),
            'speed_per_omega_at_lowest_omega': float(speed[0] / omega[0]),
            'speed_per_omega_at_highest_omega': float(speed[-1] / omega[-1]),
            'max_omega_within_1_percent': up_to(0.01), 'max_omega_within_5_percent': up_to(0.05),
            'power_in_exponent': exponent('power_in'), 'power_loss_exponent': exponent('power_loss'),
            'kinetic_energy_exponent': exponent('kinetic_energy')}


def _shape_task(task):
    """Worker: one fixed-omega shape optimisation (module-level, picklable)."""
    evaluate_factory, case, omega, bounds, grid_points, maxiter = task
    evaluate = evaluate_factory()
    result = optimal_shape(evaluate, case, omega, bounds=bounds, grid_points=grid_points,
                           maxiter=maxiter)
    return {**dataclasses.asdict(result), 'rollouts_run': evaluate.rollouts_run}


def figure5(pmap: ParallelMap, evaluate_factory, base: RolloutCase, ratios, link_counts, *,
            omega: float = 2.0, bounds: Bounds = DEFAULT_BOUNDS, grid_points: int = 5,
            maxiter: int = 30) -> tuple[list, dict]:
    """alpha* against C_T/C_N (at base.n_links) and beta* against n (at base's C_T/C_N)."""
    tasks, labels = [], []
    for ratio in ratios:
        case = dataclasses.replace(base, c_t=ratio * base.c_n)
        tasks.append((evaluate_factory, case, omega, bounds, grid_points, maxiter))
        labels.append(('ratio', ratio, base.n_links))
    for n in link_counts:
        tasks.append((evaluate_factory, dataclasses.replace(base, n_links=int(n)), omega, bounds,
                      grid_points, maxiter))
        labels.append(('links', base.c_t / base.c_n, int(n)))
    results = pmap.map(_shape_task, tasks, desc='figure5', unit='optimisation')
    rows = [{'sweep': sweep, 'ratio': ratio, 'n_links': n, 'alpha': r['alpha'], 'beta': r['beta'],
             'omega': r['omega'], 'power_per_speed_squared': r['power_per_speed_squared'],
             'speed': r['figures']['speed'], 'power_in': r['figures']['power_in'],
             'success': r['success']} for (sweep, ratio, n), r in zip(labels, results)]
    return rows, {'trends': trends(rows), 'rollouts_run': sum(r['rollouts_run'] for r in results)}


def trends(rows) -> dict:
    """Sign of d(alpha*)/d(ratio) and d(beta*)/d(n) (Spearman-like: +1 all up, -1 all down)."""
    def direction(xs, ys):
        steps = np.sign(np.diff(np.asarray(ys)[np.argsort(xs)]))
        return float(np.mean(steps)) if len(steps) else math.nan
    by_ratio = [r for r in rows if r['sweep'] == 'ratio']
    by_links = [r for r in rows if r['sweep'] == 'links']
    return {'alpha_vs_ratio': direction([r['ratio'] for r in by_ratio], [r['alpha'] for r in by_ratio]),
            'beta_vs_links': direction([r['n_links'] for r in by_links], [r['beta'] for r in by_links]),
            'alpha_vs_links': direction([r['n_links'] for r in by_links], [r['alpha'] for r in by_links])}


def gait_map_entries(pmap: ParallelMap, evaluate_factory, base: RolloutCase, ratios, omegas, *,
                     omega_ref: float = 2.0, bounds: Bounds = DEFAULT_BOUNDS, grid_points: int = 5,
                     maxiter: int = 30, evaluate=None) -> list[MapEntry]:
    """Optimal shape per ratio (at omega_ref) and its speed at each calibration omega."""
    tasks = [(evaluate_factory, dataclasses.replace(base, c_t=r * base.c_n), omega_ref, bounds,
              grid_points, maxiter) for r in ratios]
    shapes = pmap.map(_shape_task, tasks, desc='gait map shapes', unit='optimisation')
    evaluate = evaluate or evaluate_factory()
    calibration = [dataclasses.replace(base, c_t=r * base.c_n, alpha=s['alpha'], beta=s['beta'],
                                       gamma=0.0, omega=float(w))
                   for r, s in zip(ratios, shapes) for w in omegas]
    calibrated = evaluate(calibration, desc='gait map calibration')
    entries = []
    for i, (ratio, shape) in enumerate(zip(ratios, shapes)):
        mine = calibrated[i * len(omegas):(i + 1) * len(omegas)]
        entries.append(MapEntry(float(ratio), round(shape['alpha'], 5), round(shape['beta'], 5),
                                tuple(float(w) for w in omegas),
                                tuple(round(f['speed'], 6) for f in mine),
                                tuple(round(f['power_in'], 6) for f in mine)))
    return entries


def figure6(base: RolloutCase, gaits: dict, duration: float):
    """Single recorded rollouts on the circular path (gamma != 0): {name: (summary, trajectory)}."""
    from snake_description.description import Surface
    from snake_sim.core import FrictionModel, ServoModel, SnakeModel
    from snake_sim.core.rollout import simulate

    from .rollouts import _description
    description = _description(base.n_links, base.link_length, base.link_mass)
    model = SnakeModel.from_description(description)
    friction = FrictionModel.from_surface(Surface('study', base.c_t, base.c_n, base.mu_t, base.mu_n),
                                          kind=base.friction, paper_torque=base.paper_torque)
    servo = ServoModel.from_description(description)
    out = {}
    for name, gait in gaits.items():
        result = simulate(model, friction, gait, duration=duration, dt=base.dt, mode=base.mode,
                          servo=servo, record=True)
        out[name] = (result.summary, result.trajectory)
    return out
