"""Study sweeps: deterministic Table 2, cache, Dask path identical to the local pool, CLI errors."""
import dataclasses
import json
import subprocess
import sys

import pytest

from snake_sim.study_core import studies
from snake_sim.study_core.cache import ResultCache
from snake_sim.study_core.cases import RolloutCase
from snake_sim.study_core.optimize import Bounds
from snake_sim.study_core.rollouts import evaluate_batch
from snake_sim.study_core.runner import ParallelMap
from snake_sim.study_core.sweeps import Evaluator, EvaluatorFactory

CHEAP = RolloutCase(n_links=4, link_length=0.1, link_mass=0.4, c_t=1.0, c_n=10.0, alpha=0.7,
                    beta=0.8, gamma=0.0, omega=3.0, dt=2e-3, periods=1)
CASES = [CHEAP.with_gait(alpha=a, omega=w) for a in (0.3, 0.5, 0.7) for w in (2.5, 3.0)]


def test_table2_is_reproducible_run_to_run():
    first, _ = studies.table2(Evaluator(), CHEAP, omegas=(2.5, 3.0))
    second, _ = studies.table2(Evaluator(), CHEAP, omegas=(2.5, 3.0))
    assert first == second
    ours = [r for r in first if r['model'] == 'ours']
    # Viscous friction dissipates at least 2*C_T per second of kinetic energy: the
    # paper's P_L/K_E of 0.04..0.29 1/s cannot come out of the stated model.
    assert all(r['loss_ratio'] >= 2.0 * CHEAP.c_t for r in ours)
    assert all(r['paper_power_loss'] > 0 for r in ours)


def test_averaging_window_is_exactly_the_cases_whole_periods():
    # 3 periods at omega 4 rad/s are 2356.19 steps of 2 ms: a step count rounded down
    # would cut the window short of its last period's end.
    cases = [CHEAP.with_gait(omega=w) for w in (3.0, 4.0)]
    for case, figures in zip(cases, evaluate_batch(cases[:1]) + evaluate_batch(cases[1:])):
        assert figures['periods_averaged'] == case.periods
        assert figures['window_start'] == pytest.approx(case.skip_periods * case.period_s, abs=1e-12)
        assert figures['window_end'] == pytest.approx(case.duration_s, abs=1e-12)


def test_cache_makes_a_rerun_free(tmp_path):
    cache = ResultCache(tmp_path)
    evaluate = Evaluator(cache=cache)
    first = evaluate(CASES[:2])
    again = Evaluator(cache=ResultCache(tmp_path))
    assert again(CASES[:2]) == first and again.rollouts_run == 0


@pytest.mark.slow
def test_dask_cluster_gives_identical_results_to_the_local_pool():
    import dask.distributed as distributed
    with ParallelMap(workers=2, progress=False) as local:
        expected = Evaluator(local, batch_size=2)(CASES)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as cluster:
        with ParallelMap(scheduler=cluster.scheduler_address, progress=False) as remote:
            got = Evaluator(remote, batch_size=2)(CASES)
    assert got == expected


def run_study(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'snake_sim.study', *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize('args', [
    ['table2', '--dt', '-1'], ['optimize'], ['optimize', '--speed', 'fast'],
    ['figure4', '--omegas', '1,x'], ['table2', '--scheduler', 'localhost:8786'],
    ['table2', '--links', '1'], ['nonsense'],
])
def test_bad_options_give_one_line_and_exit_2(args):
    result = run_study(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('study: error:'), result.stderr


@pytest.mark.parametrize('speed', ['1e9', '1e-9'])
def test_optimize_refuses_a_speed_out_of_reach_at_once(speed, tmp_path):
    # Before: 1e9 gave a scipy traceback after 47 s, 1e-9 never finished.
    result = run_study('optimize', '--speed', speed, '--links', '4', '--dt', '2e-3',
                       '--periods', '1', '--workers', '1', '--quiet', '--no-cache',
                       '--output', str(tmp_path / 'out'), timeout=300)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('study: error: --speed'), result.stderr
    assert 'outside the reachable range' in lines[0]


@pytest.mark.slow
def test_optimize_json_cli(tmp_path):
    result = run_study('optimize', '--speed', '0.03', '--links', '4', '--dt', '2e-3', '--periods', '1',
                       '--workers', '2', '--quiet', '--json', '--cache', str(tmp_path / 'cache'),
                       '--output', str(tmp_path / 'out'), timeout=600)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    for key in ('alpha', 'beta', 'omega', 'speed', 'power_in', 'cost_of_transport'):
        assert key in record
    assert record['speed'] == pytest.approx(0.03, rel=2e-3)
    assert record['power_in'] <= record['baseline']['power_in']
    assert {p.suffix for p in (tmp_path / 'out').iterdir()} == {'.json', '.csv', '.png'}


def test_figure5_alpha_trend_as_our_model_gives_it():
    """alpha* rises with C_T/C_N in the shipped map (the study's output, n = 9): the paper's
    claim holds in our model. beta* rises slightly too (0.80 -> 0.91), which the paper does not say."""
    from snake_gait.core.gait_map import GaitMap
    entries = GaitMap.load().entries
    rows = [{'sweep': 'ratio', 'ratio': e.ratio, 'n_links': 9, 'alpha': e.alpha, 'beta': e.beta}
            for e in entries]
    assert studies.trends(rows)['alpha_vs_ratio'] == 1.0
    assert all(0.75 < e.beta < 0.95 for e in entries)


@pytest.mark.slow
def test_figure5_beta_trend_as_our_model_gives_it():
    """beta* falls with n in our model, as the paper claims: the full study (servo, dt 1 ms,
    omega 2, n = 8 base) gives 1.517, 1.190, 0.961, 0.802, 0.688, 0.545 rad for n = 4, 6, 8,
    10, 12, 16. Here the same figure5 code, kinematic drive, 2 ms steps, omega 3, a 3 x 3
    start grid (beta 0.3, 1.05, 1.8): a minimiser that does not move from the grid misses
    every value by more than the tolerance."""
    base = dataclasses.replace(CHEAP, mode='kinematic')
    bounds = Bounds(alpha=(0.15, 0.5), beta=(0.3, 1.8))
    with ParallelMap(workers=2, progress=False) as pmap:
        # n = 12 first: the longest task, so the two workers finish together.
        rows, meta = studies.figure5(pmap, EvaluatorFactory(None), base, [], [12, 4, 8], omega=3.0,
                                     bounds=bounds, grid_points=3, maxiter=15)
    beta = {r['n_links']: r['beta'] for r in rows}
    assert meta['trends']['beta_vs_links'] == -1.0
    assert beta == pytest.approx({4: 1.517, 8: 0.961, 12: 0.688}, abs=0.06)
    assert all(r['success'] for r in rows)
