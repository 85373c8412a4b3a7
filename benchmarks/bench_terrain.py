"""Friction estimator benchmark: can it keep up with 100 Hz joint states on one core?

Records a servo-mode run of the description's robot on each named surface (the data
/joint_states would carry, 100 Hz), then times :func:`estimate_viscous_friction` on
windows of 4 and 8 s. Prints, per window, the ratio of the window's length to the
estimate's CPU time (above 1: one core estimates faster than the data arrive, so a
node can estimate window after window) and the estimate's error.

Usage: ``python benchmarks/bench_terrain.py [--json]``.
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
from snake_sim.core.terrain import estimate_viscous_friction

GAIT = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=3.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--json', action='store_true')
    options = parser.parse_args()
    description = load_description()
    model = SnakeModel.from_description(description)
    rows = []
    for surface in ('paper_efficient', 'low_ratio', 'paper_fig3'):
        ground = description.surface(surface)
        run = simulate(model, FrictionModel(c_t=ground.c_t, c_n=ground.c_n), GAIT,
                       duration=10.0, dt=1e-3, mode='servo',
                       servo=ServoModel.from_description(description), record=True)
        for window_s in (4.0, 8.0):
            t = run.trajectory['t']
            keep = t <= t[0] + window_s
            data = [run.trajectory[k][keep][::10] for k in
                    ('t', 'joint_positions', 'joint_velocities', 'joint_torques')]
            start = time.process_time()
            found = estimate_viscous_friction(model, *data)
            cpu_s = time.process_time() - start
            rows.append({'surface': surface, 'window_s': window_s,
                         'window_per_cpu_second': window_s / cpu_s,
                         'evaluations': found.evaluations,
                         'c_t_error': found.c_t / ground.c_t - 1.0,
                         'c_n_error': found.c_n / ground.c_n - 1.0})
    if options.json:
        print(json.dumps(rows))
        return
    for row in rows:
        print(f"{row['surface']:16s} window {row['window_s']:3.0f} s: "
              f"{row['window_per_cpu_second']:5.2f}x faster than the data arrive "
              f"({row['evaluations']} model runs); C_T error {100 * row['c_t_error']:+.3f} %, "
              f"C_N {100 * row['c_n_error']:+.3f} %")


if __name__ == '__main__':
    main()
