"""The gait tunes itself: least measured input power at a commanded speed (ROS-free).

An ask/tell optimiser (as scipy's and scikit-optimize's are driven): :meth:`GaitTuner.ask`
gives the next gait to run, :meth:`GaitTuner.tell` takes what was measured on it (input
power W and speed m/s, averaged over whole gait periods after the change settled). It
adjusts the shape (alpha, beta) to minimise the power needed at the target speed V,
while omega holds the speed at V.

Method: SPSA (simultaneous perturbation stochastic approximation, Spall 1998) on the
shape in coordinates scaled to the trust region, because each measurement costs gait
periods of the robot's time and is noisy: SPSA estimates a gradient from two
measurements whatever the dimension, and its decaying gains average the noise out
(a finite-difference gradient needs four and is biased by noise; Nelder-Mead stalls
on noise; a Bayesian optimiser needs a library we do not ship). The measured cost of
a shape is the power it needs at V, P_in (V / V_measured)^2: at the low speeds of
lateral undulation the speed is close to proportional to omega for a fixed shape
and the power to its square (rate independence, the paper's Fig. 4), so a trial run
near V measures its shape's cost without first solving omega exactly; the next
omega of every trial is V over the measured speed per omega of the shape before it.

Safety: every gait asked for lies in the trust region (alpha, beta bounds) and within
the joint limits: 2 alpha + |gamma| <= the position limit, peak joint speed
2 alpha omega <= the velocity limit (alpha is lowered to keep both).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_energy.core.figures import power_at_speed

from .serpenoid import SerpenoidParams


@dataclasses.dataclass(frozen=True)
class TunerBounds:
    """rad, rad: the trust region of the shape; limits from the description."""
    alpha: tuple[float, float] = (0.1, 0.75)
    beta: tuple[float, float] = (0.3, 1.6)
    position_limit: float = 1.5708        # rad
    velocity_limit: float = 6.0           # rad/s


@dataclasses.dataclass(frozen=True)
class Trial:
    gait: SerpenoidParams
    power_in: float          # W, measured
    speed: float             # m/s, measured
    cost: float              # W, power needed at the target speed (inf if not moving)


class GaitTuner:
    """target_speed m/s; start: the first gait (its gamma is kept); bounds: TunerBounds.

    gain, perturbation: SPSA's a and c in the scaled coordinates (the trust region is
    the unit square); seed: the perturbation signs' generator (reproducible runs).
    """

    def __init__(self, target_speed: float, start: SerpenoidParams,
                 bounds: TunerBounds = TunerBounds(), *, gain: float = 0.08,
                 perturbation: float = 0.08, seed: int = 0):
        if not (math.isfinite(target_speed) and target_speed > 0):
            raise ValueError(f'target_speed must be > 0 m/s, got {target_speed!r}')
        if not start.omega > 0:
            raise ValueError(f'the start gait must move (omega > 0), got {start.omega!r}')
        self.target_speed = float(target_speed)
        self.bounds = bounds
        self.gamma = start.gamma
        self._low = np.array([bounds.alpha[0], bounds.beta[0]])
        self._span = np.array([bounds.alpha[1], bounds.beta[1]]) - self._low
        self._u = self._scaled(start.alpha, start.beta)
        self._omega = start.omega
        self._gain, self._perturbation = gain, perturbation
        self._rng = np.random.default_rng(seed)
        self._k = 0
        self._delta = np.zeros(2)
        self._plus_cost: float | None = None
        self._pending: SerpenoidParams | None = None
        self.history: list[Trial] = []

    # -- the loop -----------------------------------------------------------------------
    def ask(self) -> SerpenoidParams:
        """The next gait to run (the same one until :meth:`tell`)."""
        if self._pending is None:
            if self._plus_cost is None:
                self._delta = self._rng.choice((-1.0, 1.0), size=2)
                sign = 1.0
            else:
                sign = -1.0
            self._pending = self._gait(self._u + sign * self._c_k() * self._delta)
        return self._pending

    def tell(self, power_in: float, speed: float) -> Trial:
        """What :meth:`ask`'s gait measured: W and m/s over whole settled periods."""
        gait = self.ask()
        cost = (power_at_speed(power_in, speed, self.target_speed) if math.isfinite(power_in)
                else math.inf)
        trial = Trial(gait, float(power_in), float(speed), cost)
        self.history.append(trial)
        self._pending = None
        if self._plus_cost is None:
            self._plus_cost = cost
            return trial
        plus, minus, self._plus_cost = self._plus_cost, cost, None
        if math.isfinite(plus) and math.isfinite(minus) and plus > 0 and minus > 0:
            # On log cost: the step is scale-free (the cost falls several-fold on the way).
            gradient = (math.log(plus) - math.log(minus)) / (2.0 * self._c_k()) / self._delta
            step = self._a_k() * gradient
            self._u = np.clip(self._u - np.clip(step, -0.2, 0.2), 0.0, 1.0)
        else:       # a trial that did not move: back toward the best shape so far
            self._u = self._scaled(self.best.gait.alpha, self.best.gait.beta)
        self._k += 1
        return trial

    # -- what it found ------------------------------------------------------------------
    @property
    def best(self) -> Trial:
        """The trial with the least cost so far (its omega rescaled to the target speed)."""
        if not self.history:
            raise ValueError('nothing measured yet')
        trial = min(self.history, key=lambda t: t.cost)
        if trial.speed > 0:
            omega = trial.gait.omega * self.target_speed / trial.speed
            trial = dataclasses.replace(trial, gait=self._limited(trial.gait.alpha,
                                                                  trial.gait.beta, omega))
        return trial

    # -- internals ----------------------------------------------------------------------
    def _a_k(self) -> float:
        return self._gain / (self._k + 1 + 5) ** 0.602

    def _c_k(self) -> float:
        return self._perturbation / (self._k + 1) ** 0.101

    def _scaled(self, alpha: float, beta: float) -> np.ndarray:
        return np.clip((np.array([alpha, beta]) - self._low) / self._span, 0.0, 1.0)

    def _gait(self, u: np.ndarray) -> SerpenoidParams:
        u = np.clip(u, 0.0, 1.0)
        alpha, beta = self._low + u * self._span
        return self._limited(float(alpha), float(beta), self._omega_for(u))

    def _omega_for(self, u: np.ndarray) -> float:
        """rad/s expected to give the target speed at shape u: V over the speed per omega
        measured at the nearest shape tried (the speed per omega varies with the shape;
        the start's omega before anything moved)."""
        moving = [t for t in self.history if t.speed > 0]
        if not moving:
            return self._omega
        nearest = min(moving, key=lambda t: float(np.sum(
            (self._scaled(t.gait.alpha, t.gait.beta) - u) ** 2)))
        return self.target_speed * nearest.gait.omega / nearest.speed

    def _limited(self, alpha: float, beta: float, omega: float) -> SerpenoidParams:
        """The gait with alpha lowered into the joint limits (position, peak speed)."""
        b = self.bounds
        alpha = min(alpha, (b.position_limit - abs(self.gamma)) / 2.0,
                    b.velocity_limit / (2.0 * abs(omega)) if omega else math.inf)
        return SerpenoidParams(alpha=alpha, beta=beta, gamma=self.gamma, omega=float(omega))
