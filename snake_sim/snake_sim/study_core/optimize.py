"""The gait optimiser: (alpha, beta, omega) of least input power at a prescribed mean speed V.

With viscous friction and light links the motion is nearly rate-independent:
at a fixed shape (alpha, beta), V_cm ~ k*omega and P_in ~ p*omega^2 (the
paper's Fig. 4 finding, checked by ``study figure4``). The power needed to
reach V with a shape is then ``J(alpha, beta) = P_in * (V / V_cm)^2`` measured
at any one omega, and the 3-D constrained problem reduces to a 2-D bounded
one. So the optimiser:

1. solves omega (secant) for the paper's shape (alpha 0.7, beta 0.8) at V:
   the baseline, and the reference omega_ref;
2. evaluates J on a coarse (alpha, beta) grid at omega_ref (one batched,
   parallel sweep), starts from its best point and moves omega_ref to
   omega_ref * V / V_cm of that point;
3. minimises J at omega_ref with L-BFGS-B (scipy.optimize.minimize), the
   central-difference gradient's four gaits and the centre run as one
   batched rollout (omega is fixed there, so the averaging window is fixed and
   J is smooth);
4. solves omega (secant) for the optimal shape at V and reports the true
   figures there; if that omega is more than 10 % from omega_ref, repeats 3
   at the new omega (the rate-independence is only approximate).

The ``cost_of_transport`` objective ``P_in/(m g V)`` differs from ``power``
by a constant at a prescribed speed: both give the same gait (kept as an
option because the reported figure differs). Bounds: alpha keeps the joint
swing 2*alpha within the position limit; the peak joint speed 2*alpha*omega
is checked against the servo's no-load speed and reported.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import optimize

from snake_energy.core.figures import power_at_speed
from snake_gait.core import PAPER_EFFICIENT_GAIT

from .cases import RolloutCase

OBJECTIVES = ('power', 'cost_of_transport')
# Normalised J (1 at the start) given to the minimiser for shapes that do not move forward.
_NOT_MOVING = 1e9


@dataclasses.dataclass(frozen=True)
class Bounds:
    """rad, rad, rad/s; velocity_limit rad/s bounds the peak joint speed 2*alpha*omega."""
    alpha: tuple[float, float] = (0.05, 0.78)
    beta: tuple[float, float] = (0.1, 2.0)
    omega: tuple[float, float] = (0.05, 4.0)
    velocity_limit: float = 6.0

    @classmethod
    def from_description(cls, description) -> Bounds:
        """Joint swing 2*alpha within the position limit; omega within the gait's max_omega."""
        return cls(alpha=(0.05, 0.5 * description.limits.position - 1e-3),
                   omega=(0.05, description.gait.max_omega),
                   velocity_limit=description.limits.velocity)


DEFAULT_BOUNDS = Bounds()


@dataclasses.dataclass(frozen=True)
class SpeedSolution:
    """omega (rad/s) at which a fixed shape reaches ``speed`` (m/s), and its figures."""
    omega: float
    figures: dict
    converged: bool
    evaluations: int


@dataclasses.dataclass(frozen=True)
class GaitOptimum:
    """Result in scipy's shape: ``x`` = (alpha, beta, omega), ``fun`` the objective's value."""
    x: tuple[float, float, float]
    success: bool
    message: str
    fun: float
    nit: int
    nfev: int
    objective: str
    target_speed: float
    figures: dict
    baseline: SpeedSolution | None

    @property
    def alpha(self) -> float:
        return self.x[0]

    @property
    def beta(self) -> float:
        return self.x[1]

    @property
    def omega(self) -> float:
        return self.x[2]

    @property
    def saving(self) -> float:
        """1 - P_in(optimum) / P_in(paper's shape at the same speed) (NaN without baseline)."""
        if self.baseline is None:
            return math.nan
        return 1.0 - self.figures['power_in'] / self.baseline.figures['power_in']

    def as_dict(self) -> dict:
        out = {'alpha': self.alpha, 'beta': self.beta, 'omega': self.omega,
               'target_speed': self.target_speed, 'objective': self.objective,
               'success': self.success, 'message': self.message, 'nit': self.nit,
               'nfev': self.nfev, **self.figures}
        if self.baseline is not None:
            out['baseline'] = {'alpha': PAPER_EFFICIENT_GAIT.alpha,
                               'beta': PAPER_EFFICIENT_GAIT.beta, 'omega': self.baseline.omega,
                               'converged': self.baseline.converged, **self.baseline.figures}
            out['saving'] = self.saving
        return out


def solve_omega_for_speed(evaluate, case: RolloutCase, speed: float, *, omega_probe: float = 2.0,
                          omega_max: float = 8.0, rtol: float = 1e-4) -> SpeedSolution:
    """omega at which ``case``'s shape reaches mean COM ``speed`` (m/s), by the secant method.

    Starts from the linear estimate V/omega measured at ``omega_probe`` (the
    speed is close to proportional to omega, paper's Fig. 4).
    """
    if not speed > 0:
        raise ValueError(f'speed must be > 0 m/s, got {speed}')
    count = 0

    def figures(omega):
        nonlocal count
        count += 1
        return evaluate([case.with_gait(omega=float(omega))])[0]

    probe = figures(omega_probe)['speed']
    if not probe > 0:
        raise ValueError(f'the shape (alpha {case.alpha}, beta {case.beta}) does not move '
                         f'forward (speed {probe:g} m/s at omega {omega_probe})')
    first = min(speed / probe * omega_probe, omega_max)
    result = optimize.root_scalar(lambda w: figures(min(max(w, 1e-3), omega_max))['speed'] - speed,
                                  method='secant', x0=omega_probe, x1=first, rtol=rtol, maxiter=20)
    omega = float(min(max(result.root, 1e-3), omega_max))
    final = figures(omega)
    converged = bool(result.converged) and abs(final['speed'] - speed) <= 1e-3 * speed
    return SpeedSolution(omega, final, converged, count)


def required_power(figures: dict, speed: float) -> float:
    """W, P_in scaled to reach ``speed`` at the same shape (figures.power_at_speed)."""
    return power_at_speed(figures['power_in'], figures['speed'], speed)


def shape_grid(bounds: Bounds, points: int) -> list[tuple[float, float]]:
    """(alpha, beta) pairs on a ``points`` x ``points`` grid inside the bounds."""
    alphas = np.linspace(*bounds.alpha, points)
    betas = np.linspace(*bounds.beta, points)
    return [(float(a), float(b)) for a in alphas for b in betas]


class SpeedOutOfReach(ValueError):
    """The target speed is outside what any shape inside the bounds reaches."""


def reachable_speed_range(evaluate, case: RolloutCase, bounds: Bounds = DEFAULT_BOUNDS,
                          grid_points: int = 5) -> tuple[float, float]:
    """(slowest m/s, fastest m/s) the shape grid reaches with omega inside the bounds.

    One batch of short rollouts at the fastest omega; the slow end follows by rate
    independence (V proportional to omega for a fixed shape, close to exact at slow
    omega where inertia is negligible), since a rollout at the slowest omega lasts whole
    periods of 2 pi / omega_min (minutes of sim time).
    """
    omega_min, omega_max = bounds.omega
    speeds = [f['speed'] for f in evaluate([case.with_gait(alpha=a, beta=b, gamma=0.0,
                                                           omega=omega_max)
                                            for a, b in shape_grid(bounds, grid_points)],
                                           desc='optimize speed range')]
    forward = [v for v in speeds if v > 0]
    if not forward:
        raise SpeedOutOfReach(f'no shape inside the bounds moves forward (omega {omega_max:g} '
                              f'rad/s)')
    return min(forward) * omega_min / omega_max, max(forward)


def optimize_gait(evaluate, case: RolloutCase, speed: float, *, objective: str = 'power',
                  bounds: Bounds = DEFAULT_BOUNDS, grid_points: int = 5, step: float = 2e-3,
                  max_rounds: int = 3, maxiter: int = 30) -> GaitOptimum:
    """Least-``objective`` (alpha, beta, omega) for ``case``'s robot and ground at ``speed`` m/s.

    evaluate: a callable list[RolloutCase] -> list[dict] (an :class:`Evaluator`);
    case: the robot, ground and stepping (its gait fields are ignored).
    grid_points: per axis of the starting grid; step: rad, central-difference step.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f'objective must be one of {OBJECTIVES}, got {objective!r}')
    if not speed > 0:
        raise ValueError(f'speed must be > 0 m/s, got {speed}')
    # At once, before a long search that cannot end well (a target beyond reach failed
    # in scipy after 47 s; a tiny one asked for rollouts of a near-zero omega, for ever).
    slowest, fastest = reachable_speed_range(evaluate, case, bounds, grid_points)
    if not slowest <= speed <= fastest:
        raise SpeedOutOfReach(
            f'speed {speed:g} m/s is outside the reachable range {slowest:.3g} .. '
            f'{fastest:.3g} m/s (alpha {bounds.alpha[0]:g}..{bounds.alpha[1]:.3g} rad, beta '
            f'{bounds.beta[0]:g}..{bounds.beta[1]:g} rad, omega {bounds.omega[0]:g}..'
            f'{bounds.omega[1]:g} rad/s)')
    paper = case.with_gait(alpha=min(PAPER_EFFICIENT_GAIT.alpha, bounds.alpha[1]),
                           beta=PAPER_EFFICIENT_GAIT.beta, gamma=0.0)
    base = solve_omega_for_speed(evaluate, paper, speed, omega_max=bounds.omega[1])
    lower = np.array([bounds.alpha[0], bounds.beta[0]])
    upper = np.array([bounds.alpha[1], bounds.beta[1]])
    omega_ref = base.omega
    grid = shape_grid(bounds, grid_points)
    grid_figures = evaluate([case.with_gait(alpha=a, beta=b, gamma=0.0, omega=omega_ref)
                             for a, b in grid], desc='optimize grid')
    best = int(np.argmin([required_power(f, speed) for f in grid_figures]))
    x = np.array(grid[best])
    # Rate-independence: the best shape reaches V near omega_ref * V / V_cm.
    omega_ref = float(np.clip(omega_ref * speed / grid_figures[best]['speed'], *bounds.omega))
    nfev, nit, message, converged = len(grid) + base.evaluations, 0, '', False
    for _ in range(max_rounds):
        result, count = _minimise_shape(evaluate, case, speed, omega_ref, x, lower, upper, step,
                                        maxiter)
        x, nfev, nit, message = result.x, nfev + count, nit + result.nit, str(result.message)
        converged = bool(result.success)
        shaped = case.with_gait(alpha=float(x[0]), beta=float(x[1]), gamma=0.0)
        solution = solve_omega_for_speed(evaluate, shaped, speed, omega_probe=omega_ref,
                                         omega_max=bounds.omega[1])
        nfev += solution.evaluations
        if abs(solution.omega / omega_ref - 1.0) <= 0.1:
            break
        omega_ref = solution.omega
    figures = solution.figures
    problems = []
    if not solution.converged:
        problems.append(f'speed {figures["speed"]:.4g} m/s misses the target {speed:.4g} m/s')
    if 2.0 * x[0] * solution.omega > bounds.velocity_limit:
        problems.append(f'peak joint speed {2 * x[0] * solution.omega:.3g} rad/s exceeds the '
                        f'servo limit {bounds.velocity_limit:g} rad/s')
    value = _objective(figures, objective, case, speed)
    return GaitOptimum(x=(float(x[0]), float(x[1]), solution.omega),
                       success=converged and not problems,
                       message='; '.join([message] + problems), fun=value, nit=nit, nfev=nfev,
                       objective=objective, target_speed=float(speed), figures=figures,
                       baseline=base)


def _minimise_shape(evaluate, case, speed, omega, x0, lower, upper, step, maxiter):
    """L-BFGS-B on J(alpha, beta) at a fixed omega; value and gradient from one batch."""
    memo: dict[tuple, tuple] = {}
    count = 0
    scale = None

    def value_and_gradient(x):
        nonlocal count, scale
        key = tuple(np.round(x, 12))
        if key not in memo:
            # Keep the stencil inside the bounds (one-sided at a bound).
            plus = np.minimum(x + step, upper)
            minus = np.maximum(x - step, lower)
            points = [x, (plus[0], x[1]), (minus[0], x[1]), (x[0], plus[1]), (x[0], minus[1])]
            figures = evaluate([case.with_gait(alpha=float(a), beta=float(b), gamma=0.0,
                                               omega=omega) for a, b in points],
                               desc='optimize')
            count += len(points)
            costs = np.array([required_power(f, speed) for f in figures])
            if scale is None:
                scale = costs[0] if math.isfinite(costs[0]) and costs[0] > 0 else 1.0
            costs = costs / scale
            centre = np.array([x[0], x[1]])
            gradient = np.array([_difference(costs[0], costs[1 + 2 * i], costs[2 + 2 * i], centre[i],
                                             plus[i], minus[i]) for i in range(2)])
            # A shape that does not move forward has J = inf; L-BFGS-B (scipy 1.17) stops
            # and reports convergence on an infinite value, but backtracks from a large one.
            value = float(costs[0]) if math.isfinite(costs[0]) else _NOT_MOVING
            memo[key] = (value, gradient)
        return memo[key]

    result = optimize.minimize(value_and_gradient, np.clip(x0, lower, upper), jac=True,
                               method='L-BFGS-B', bounds=list(zip(lower, upper)),
                               options={'maxiter': maxiter, 'ftol': 1e-7, 'gtol': 1e-5})
    return result, count


def _difference(centre, up, down, x, x_up, x_down) -> float:
    """Central difference of J, one-sided where a neighbour does not move forward (J = inf)."""
    if not math.isfinite(centre):
        return 0.0
    if not math.isfinite(up):
        up, x_up = centre, x
    if not math.isfinite(down):
        down, x_down = centre, x
    return (up - down) / (x_up - x_down) if x_up > x_down else 0.0


def _objective(figures: dict, objective: str, case: RolloutCase, speed: float) -> float:
    if objective == 'power':
        return figures['power_in']
    # The rollout's cost of transport (its own g and speed), rescaled to the target speed.
    return figures['cost_of_transport'] * abs(figures['speed']) / speed


@dataclasses.dataclass(frozen=True)
class ShapeOptimum:
    """The shape (alpha, beta rad) of least J = P_in/V_cm^2 (W s^2/m^2) at a fixed omega."""
    alpha: float
    beta: float
    omega: float
    power_per_speed_squared: float
    figures: dict
    success: bool
    nfev: int


def optimal_shape(evaluate, case: RolloutCase, omega: float, *, bounds: Bounds = DEFAULT_BOUNDS,
                  grid_points: int = 5, step: float = 2e-3, maxiter: int = 30) -> ShapeOptimum:
    """Steps 2-3 of the module doc at a fixed omega (rad/s): the speed-independent shape.

    J = P_in/V_cm^2 is the power needed per (m/s)^2 at that shape; with
    rate-independence it does not depend on omega or the target speed.
    """
    grid = shape_grid(bounds, grid_points)
    figures = evaluate([case.with_gait(alpha=a, beta=b, gamma=0.0, omega=omega) for a, b in grid],
                       desc='shape grid')
    x = np.array(grid[int(np.argmin([required_power(f, 1.0) for f in figures]))])
    lower = np.array([bounds.alpha[0], bounds.beta[0]])
    upper = np.array([bounds.alpha[1], bounds.beta[1]])
    result, count = _minimise_shape(evaluate, case, 1.0, omega, x, lower, upper, step, maxiter)
    alpha, beta = (float(v) for v in result.x)
    final = evaluate([case.with_gait(alpha=alpha, beta=beta, gamma=0.0, omega=omega)])[0]
    return ShapeOptimum(alpha, beta, float(omega), required_power(final, 1.0), final,
                        bool(result.success), len(grid) + count + 1)
