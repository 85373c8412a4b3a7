"""Energy-study benchmark: batched sweep vs single rollouts, 2 workers vs 1, cached rerun vs cold.

All figures are measured in this one run, on the same cases (an optimiser-style
(alpha, beta) grid at one omega, so every case has the same duration and the
sweep splits into batches of ``DEFAULT_BATCH_SIZE``), through the study's own
:class:`~snake_sim.study_core.sweeps.Evaluator`:

1. looping single rollouts (batch size 1) against the batched sweep, one process
   (CPU seconds of this process; wall seconds printed too);
2. the batched sweep on a process pool of 2 workers against 1 (wall seconds:
   the work runs in child processes; the machine is shared, so the load
   average is printed before and after);
3. a rerun answered from the result cache against the cold run that filled it
   (wall seconds, same process).

Each path runs ``--repeat`` times and the fastest run counts (the other users'
load only ever adds time). Every path must give the same figures (batch vs single to 1e-9 relative; the
pool, the cache and the batched run bit for bit), or the script exits 1.
BLAS runs on one thread (set below, before NumPy loads), as the study should.

Usage: ``python benchmarks/bench_study.py [--cases N] [--repeat K] [--mode servo|kinematic] [--json]``.
"""
from __future__ import annotations

import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from snake_sim.study_core.cache import ResultCache  # noqa: E402
from snake_sim.study_core.cases import RolloutCase  # noqa: E402
from snake_sim.study_core.runner import ParallelMap  # noqa: E402
from snake_sim.study_core.sweeps import DEFAULT_BATCH_SIZE, Evaluator  # noqa: E402

COMPARED = ('speed', 'power_in', 'power_loss', 'kinetic_energy', 'tracking_error_rms')


def sweep_cases(count: int, mode: str) -> list[RolloutCase]:
    """``count`` shapes on an (alpha, beta) grid at omega 3 rad/s: n = 8, the paper's ground."""
    side = math.ceil(math.sqrt(count))
    shapes = [(a, b) for a in np.linspace(0.2, 0.7, side) for b in np.linspace(0.5, 1.5, side)][:count]
    base = RolloutCase(n_links=8, link_length=0.1, link_mass=0.4, c_t=1.0, c_n=10.0, alpha=0.5,
                       beta=0.8, gamma=0.0, omega=3.0, mode=mode, periods=1)
    return [base.with_gait(alpha=float(a), beta=float(b)) for a, b in shapes]


def timed(fn, repeat: int):
    """(CPU seconds of this process, wall seconds, result) of the fastest (by wall) of ``repeat`` runs."""
    best = None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        run = (time.process_time() - cpu, time.perf_counter() - wall, result)
        if best is None or run[1] < best[1]:
            best = run
    return best


def same(a: list[dict], b: list[dict], rtol: float) -> bool:
    return all(np.isclose(x[k], y[k], rtol=rtol, atol=1e-15) for x, y in zip(a, b) for k in COMPARED)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=32, help='rollouts in the sweep (default 32)')
    parser.add_argument('--repeat', type=int, default=3, help='runs per path, fastest counts (default 3)')
    parser.add_argument('--mode', choices=('servo', 'kinematic'), default='servo')
    parser.add_argument('--json', action='store_true', help='also print the figures as one JSON object')
    args = parser.parse_args(argv)
    cases = sweep_cases(args.cases, args.mode)
    simulated = sum(c.duration_s for c in cases)
    load_before = os.getloadavg()
    print(f'{len(cases)} rollouts, n = 8, {args.mode} mode, dt 1 ms, {cases[0].duration_s:.2f} s simulated '
          f'each; batches of {DEFAULT_BATCH_SIZE}; fastest of {args.repeat}; load average '
          f'{load_before[0]:.2f} ({os.cpu_count()} cores)')
    figures = {'cases': len(cases), 'simulated_s': simulated, 'load_before': load_before[0]}

    with ParallelMap(workers=1, progress=False) as serial:
        single_cpu, single_wall, single = timed(lambda: Evaluator(serial, batch_size=1)(cases), args.repeat)
        with tempfile.TemporaryDirectory() as folder:
            def cold():
                shutil.rmtree(folder)
                return Evaluator(serial, cache=ResultCache(folder))(cases)
            cold_cpu, cold_wall, batched = timed(cold, args.repeat)
            _, cached_wall, cached = timed(lambda: Evaluator(serial, cache=ResultCache(folder))(cases),
                                           args.repeat)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    with ParallelMap(workers=2, progress=False) as pool:
        _, pool_wall, pooled = timed(lambda: Evaluator(pool)(cases), args.repeat)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)      # workers are reaped at pool shutdown
    pool_cpu = (after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime) / args.repeat

    figures.update(single_cpu_s=single_cpu, single_wall_s=single_wall, batched_cpu_s=cold_cpu,
                   batched_wall_s=cold_wall, pool2_wall_s=pool_wall, pool2_cpu_s=pool_cpu,
                   cached_wall_s=cached_wall,
                   batched_vs_single=single_cpu / cold_cpu, pool2_vs_pool1=cold_wall / pool_wall,
                   cached_vs_cold=cold_wall / cached_wall, load_after=os.getloadavg()[0])
    print(f'1. batched sweep vs looping single rollouts (1 process): {single_cpu:.2f} s -> {cold_cpu:.2f} s '
          f'CPU = {figures["batched_vs_single"]:.2f} x faster (wall {single_wall:.2f} -> {cold_wall:.2f} s; '
          f'{simulated / cold_cpu:.0f} x real time)')
    print(f'2. process pool, 2 workers vs 1: {cold_wall:.2f} s -> {pool_wall:.2f} s wall = '
          f'{figures["pool2_vs_pool1"]:.2f} x faster (workers\' CPU {pool_cpu:.2f} s per run, '
          f'{pool_cpu / pool_wall:.2f} cores busy)')
    print(f'3. cached rerun vs cold: {cold_wall:.2f} s -> {cached_wall * 1e3:.1f} ms wall = '
          f'{figures["cached_vs_cold"]:.0f} x faster')
    print(f'load average after: {figures["load_after"]:.2f}')
    if args.json:
        print(json.dumps(figures))
    if not (same(single, batched, 1e-9) and pooled == batched and cached == batched):
        print('error: the paths gave different figures', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
