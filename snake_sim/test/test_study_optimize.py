"""The optimiser against brute force, the speed solve, and its behaviour where a shape does not move.

Rollout tests use a cheap case (4 links, coarse step)."""
import numpy as np
import pytest

from snake_sim.study_core.cases import RolloutCase
from snake_sim.study_core.optimize import Bounds, optimal_shape, required_power, solve_omega_for_speed
from snake_sim.study_core.sweeps import Evaluator

CHEAP = RolloutCase(n_links=4, link_length=0.1, link_mass=0.4, c_t=1.0, c_n=10.0, alpha=0.5,
                    beta=0.8, gamma=0.0, omega=3.0, dt=2e-3, periods=1)
BOUNDS = Bounds(alpha=(0.2, 0.7), beta=(0.6, 1.6))


@pytest.mark.slow
def test_optimal_shape_matches_a_brute_force_grid():
    evaluate = Evaluator()
    found = optimal_shape(evaluate, CHEAP, 3.0, bounds=BOUNDS, grid_points=3, maxiter=15)
    alphas, betas = np.linspace(*BOUNDS.alpha, 7), np.linspace(*BOUNDS.beta, 7)
    grid = [(a, b) for a in alphas for b in betas]
    costs = [required_power(f, 1.0) for f in evaluate(
        [CHEAP.with_gait(alpha=float(a), beta=float(b), omega=3.0) for a, b in grid])]
    best = grid[int(np.argmin(costs))]
    # The optimiser is at least as good as the best grid point, and near it.
    assert found.power_per_speed_squared <= min(costs) * (1 + 1e-6)
    assert abs(found.alpha - best[0]) <= alphas[1] - alphas[0]
    assert abs(found.beta - best[1]) <= betas[1] - betas[0]


@pytest.mark.slow
def test_speed_solve_hits_the_target():
    solution = solve_omega_for_speed(Evaluator(), CHEAP, 0.05)
    assert solution.converged
    assert solution.figures['speed'] == pytest.approx(0.05, rel=1e-3)


def test_optimiser_backs_off_shapes_that_do_not_move():
    """An analytic J (minimum 1 at alpha 0.4, beta 1.0) with no forward motion for alpha > 0.6:
    the first L-BFGS-B step from the grid corner lands there. An infinite value made scipy's
    L-BFGS-B stop at its start and report success; the optimiser must reach the minimum."""
    def evaluate(cases, desc=''):
        figures = []
        for case in cases:
            cost = 1.0 + ((case.alpha - 0.4) / 0.1) ** 2 + ((case.beta - 1.0) / 0.3) ** 2
            speed = 0.1 if case.alpha <= 0.6 else -0.01
            figures.append({'speed': speed, 'power_in': cost * speed ** 2})
        return figures

    found = optimal_shape(evaluate, CHEAP, 3.0, grid_points=2)
    assert found.success
    assert (found.alpha, found.beta) == pytest.approx((0.4, 1.0), abs=1e-3)
    assert found.power_per_speed_squared == pytest.approx(1.0, rel=1e-4)
