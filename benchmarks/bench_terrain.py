"""Friction estimator benchmark: can it keep up with 100 Hz joint states on one core?

Records a servo-mode run of the description's robot on each named surface (the data
/joint_states would carry, 100 Hz), then times :func:`estimate_viscous_friction` on
windows of 4 and 8 s. Prints, per window, the ratio of the window's length to the
estimate's CPU time (above 1: one core estimates faster than the data arrive, so a
node can estimate window after window) and the estimate's error.

Also, per surface, a warm start as terrain_estimator makes it (``period_s`` 2 s later,
from the previous window's estimate: the ground changes slowly), the node's steady cost.

``--friction coulomb``: the same for Coulomb ground and
:func:`estimate_coulomb_friction` (errors of mu_T, mu_N; ~10x the viscous cost).

Usage: ``python benchmarks/bench_terrain.py [--friction viscous|coulomb] [--json]``.
"""
from __future__ import annotations

import argparse
import json
import time

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel
from snake_sim.core.terrain import estimate_coulomb_friction, estimate_viscous_friction

GAIT = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=3.0)
NODE_PERIOD_S = 2.0     # s, terrain_estimator's default period_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--friction', choices=('viscous', 'coulomb'), default='viscous')
    options = parser.parse_args()
    coulomb = options.friction == 'coulomb'
    estimate = estimate_coulomb_friction if coulomb else estimate_viscous_friction
    description = load_description()
    model = SnakeModel.from_description(description)
    rows = []
    for surface in ('paper_efficient', 'low_ratio', 'paper_fig3'):
        ground = description.surface(surface)
        truth = (ground.mu_t, ground.mu_n) if coulomb else (ground.c_t, ground.c_n)
        run = simulate(model, FrictionModel.from_surface(ground, kind=options.friction), GAIT,
                       duration=10.0, dt=1e-3, mode='servo',
                       servo=ServoModel.from_description(description), record=True)
        t = run.trajectory['t']
        found = None
        for start_s, window_s in ((0.0, 4.0), (0.0, 8.0), (NODE_PERIOD_S, 8.0)):
            warm = start_s > 0.0          # from the estimate of the window before
            keep = (t >= t[0] + start_s) & (t <= t[0] + start_s + window_s)
            data = [run.trajectory[k][keep][::10] for k in
                    ('t', 'joint_positions', 'joint_velocities', 'joint_torques')]
            options_ = {'initial': (found.c_t, found.c_n)} if warm else {}
            start = time.process_time()
            found = estimate(model, *data, **options_)
            cpu_s = time.process_time() - start
            rows.append({'surface': surface, 'window_s': window_s, 'warm_start': warm,
                         'window_per_cpu_second': window_s / cpu_s,
                         'evaluations': found.evaluations,
                         'c_t_error': found.c_t / truth[0] - 1.0,
                         'c_n_error': found.c_n / truth[1] - 1.0})
    if options.json:
        print(json.dumps(rows))
        return
    names = ('mu_T', 'mu_N') if coulomb else ('C_T', 'C_N')
    for row in rows:
        start = 'warm' if row['warm_start'] else 'cold'
        print(f"{row['surface']:16s} window {row['window_s']:3.0f} s {start}: "
              f"{row['window_per_cpu_second']:5.2f}x faster than the data arrive "
              f"({row['evaluations']} model runs); {names[0]} error {100 * row['c_t_error']:+.3f} %, "
              f"{names[1]} {100 * row['c_n_error']:+.3f} %")


if __name__ == '__main__':
    main()
