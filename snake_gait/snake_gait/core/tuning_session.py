"""One online tuning run on a live robot or simulator: when to ask, measure, stop (ROS-free).

The ``gait_tuner`` node's policy around :class:`~snake_gait.core.tuner.GaitTuner`:

1. a trial's gait is sent to the gait node (which validates and slews it);
2. the trial settles from the moment the gait node reports that its current gait *is*
   the trial's (the slew is over: measured on its status, not guessed from the
   rates) for ``settle_periods`` periods of the new gait;
3. it is measured by the first energy-monitor window that starts after that and
   averages at least ``measure_periods`` whole periods (P_in W, net speed m/s);
4. after ``trials`` trials the best gait (omega rescaled to the target speed) is
   sent and the run is done. A fault (any ERROR status, e.g. the bridge's e-stop)
   stops the run at once and sends the best gait measured so far, or the start
   gait if nothing was measured (a gait that was already run safely).

Times are the stack's clock (message stamps, s). Every method returns the gait the
node must send next, or None.
"""
from __future__ import annotations

import dataclasses
import enum
import math
from typing import Callable

from .serpenoid import SerpenoidParams
from .tuner import GaitTuner, Trial

GAIT_MATCH_TOLERANCE = 1e-6     # rad, rad/s: the gait node's current gait is the trial's


class TuningState(enum.StrEnum):
    IDLE = 'idle'                   # not started, or disabled
    SLEWING = 'slewing'             # the trial's gait is sent; the gait node moves to it
    SETTLING = 'settling'           # at the trial's gait; waiting for a settled window
    DONE = 'done'                   # all trials run; the best gait is set
    STOPPED = 'stopped'             # a fault or a refused gait; the best safe gait is set


@dataclasses.dataclass(frozen=True)
class MonitorWindow:
    """The energy monitor's figures: window start s (stack clock), whole periods, W, m/s."""
    start_s: float
    periods: int
    power_in: float
    speed: float


class TuningSession:
    """``make_tuner``: a fresh :class:`GaitTuner` (called at the first enable and at reset)."""

    def __init__(self, make_tuner: Callable[[], GaitTuner], start: SerpenoidParams, *,
                 trials: int, settle_periods: float = 2.0, measure_periods: int = 1):
        self.check(trials, settle_periods, measure_periods)
        self._make_tuner = make_tuner
        self.start_gait = start
        self.trials = int(trials)
        self.settle_periods = float(settle_periods)
        self.measure_periods = int(measure_periods)
        self.tuner = make_tuner()
        self.state = TuningState.IDLE
        self.reason = 'waiting for ~/enable'
        self.trial_gait: SerpenoidParams | None = None
        self.settled_at_s = math.inf     # s, a window starting here or later is measured

    @staticmethod
    def check(trials: int, settle_periods: float, measure_periods: int) -> None:
        """Raise ValueError naming a bad run setting."""
        if trials < 2:
            raise ValueError(f'trials must be >= 2 (SPSA measures in pairs), got {trials}')
        if not (math.isfinite(settle_periods) and settle_periods >= 0):
            raise ValueError(f'settle_periods must be >= 0, got {settle_periods}')
        if measure_periods < 1:
            raise ValueError(f'measure_periods must be >= 1, got {measure_periods}')

    # -- operator ---------------------------------------------------------------------
    def enable(self) -> SerpenoidParams | None:
        """Start (or go on after a disable); the gait to send."""
        if self.state in (TuningState.SLEWING, TuningState.SETTLING):
            return None
        if self.state in (TuningState.DONE, TuningState.STOPPED):
            self.reset()
        return self._next_trial('tuning')

    def disable(self) -> SerpenoidParams | None:
        """Stop here: the best gait so far (None if nothing was measured: the gait stays)."""
        if self.state not in (TuningState.SLEWING, TuningState.SETTLING):
            return None
        return self._finish(TuningState.IDLE, 'disabled by operator')

    def reset(self) -> None:
        """Forget every trial (a fresh tuner); stays idle until enabled."""
        self.tuner = self._make_tuner()
        self.state, self.reason = TuningState.IDLE, 'reset'
        self.trial_gait, self.settled_at_s = None, math.inf

    # -- what the stack reports -----------------------------------------------------------
    def gait_status(self, current: SerpenoidParams, stamp_s: float) -> None:
        """The gait node's current gait at ``stamp_s``: once it is the trial's, settle."""
        if self.state is not TuningState.SLEWING or not _same_gait(current, self.trial_gait):
            return
        self.state, self.reason = TuningState.SETTLING, 'settling'
        self.settled_at_s = stamp_s + self.settle_periods * self.trial_gait.period

    def monitor_window(self, window: MonitorWindow) -> SerpenoidParams | None:
        """The monitor's latest figures: a settled window measures the trial."""
        if self.state is not TuningState.SETTLING or window.start_s < self.settled_at_s:
            return None
        if window.periods < self.measure_periods:
            # Settled, yet the monitor's window holds too few periods of this gait.
            self.reason = (f'waiting for a monitor window of {self.measure_periods} whole '
                           f'period(s) of {self.trial_gait.period:.2f} s: the energy '
                           f"monitor's window_s must be longer")
            return None
        self.tuner.tell(window.power_in, window.speed)
        if len(self.tuner.history) >= self.trials:
            return self._finish(TuningState.DONE, f'done: {self.trials} trials')
        return self._next_trial('tuning')

    def fault(self, reason: str) -> SerpenoidParams | None:
        """A fault or e-stop somewhere: stop now, back to the best safe gait."""
        if self.state not in (TuningState.SLEWING, TuningState.SETTLING):
            return None
        return self._finish(TuningState.STOPPED, f'stopped: {reason}', always=True)

    def gait_refused(self, reason: str) -> None:
        """The gait node refused a gait: stop without sending anything else."""
        self.state, self.reason = TuningState.STOPPED, f'stopped: gait refused: {reason}'

    # -- results -----------------------------------------------------------------------
    @property
    def best(self) -> Trial | None:
        return self.tuner.best if self.tuner.history else None

    @property
    def history(self) -> list[Trial]:
        return self.tuner.history

    # -- internals ---------------------------------------------------------------------
    def _next_trial(self, reason: str) -> SerpenoidParams:
        self.trial_gait = self.tuner.ask()
        self.state, self.reason = TuningState.SLEWING, reason
        self.settled_at_s = math.inf
        return self.trial_gait

    def _finish(self, state: TuningState, reason: str, always: bool = False):
        self.state, self.reason = state, reason
        self.trial_gait, self.settled_at_s = None, math.inf
        best = self.best
        if best is not None:
            return best.gait
        return self.start_gait if always else None


def _same_gait(a: SerpenoidParams, b: SerpenoidParams) -> bool:
    return all(abs(getattr(a, k) - getattr(b, k)) <= GAIT_MATCH_TOLERANCE
               for k in ('alpha', 'beta', 'gamma', 'omega'))
