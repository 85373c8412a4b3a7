"""Pace fixed-step physics against the wall clock, and measure how well it does.

ROS-free. The sim node calls :meth:`RealTimePacer.steps_due` on each timer
tick, runs that many physics steps as one batch, and reports
:meth:`RealTimePacer.record`; the pacer answers with the measured real-time
factor (simulated seconds per wall second) and the load (the fraction of wall
time spent stepping: 1 - load is the margin left on this machine).

Sim time is never skipped: it is the number of physics steps run times the
step, and the node stamps with it (``/clock``). The pacer only decides how
many steps are due. Catching up is spread over ticks of at most
``max_batch_s`` simulated seconds, so the node's other callbacks (the
trajectory input) run in between. When the physics is more than
``max_lag_s`` of simulated time behind the asked pace, the pacer stops trying
to catch up: it moves its wall-clock anchor (counted in
:attr:`RealTimePacer.overruns`, the simulated time it no longer owes summed in
:attr:`RealTimePacer.behind_target_s`), so a machine too slow for the asked
real-time factor runs the simulation slower, steadily, instead of in ever
longer bursts; the measured real-time factor shows by how much. Nodes on
sim time (``use_sim_time``) then simply run slower too, with the same physics.
"""
from __future__ import annotations

import collections
import math


class RealTimePacer:
    """dt: s per physics step; real_time_factor: simulated s per wall s (> 0);
    max_lag_s: s of simulated time the physics may owe before re-anchoring;
    max_batch_s: s of simulated time run in one tick at most;
    window_s: s of wall time the measurements average over.
    """

    def __init__(self, dt: float, real_time_factor: float = 1.0, *, max_lag_s: float = 1.0,
                 max_batch_s: float = 0.05, window_s: float = 2.0):
        for name, value in (('dt', dt), ('max_lag_s', max_lag_s), ('max_batch_s', max_batch_s),
                            ('window_s', window_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive finite number, got {value!r}')
        self.dt = float(dt)
        self.max_lag_s = float(max_lag_s)
        self.max_batch_s = float(max_batch_s)
        self.window_s = float(window_s)
        self.overruns = 0            # times the physics fell max_lag_s behind the pace
        self.behind_target_s = 0.0   # simulated s the pace was moved back by, in all
        self.lagging = False         # now more than max_lag_s behind
        self.anchor: tuple[float, float] | None = None   # (wall s, sim s) of the pace
        self._history: collections.deque = collections.deque()  # (wall s, sim s, busy s)
        self.set_real_time_factor(real_time_factor)

    def set_real_time_factor(self, real_time_factor: float) -> None:
        if not (math.isfinite(real_time_factor) and real_time_factor > 0):
            raise ValueError(f'real_time_factor must be a positive finite number, '
                             f'got {real_time_factor!r}')
        self.real_time_factor = float(real_time_factor)
        self.anchor = None   # re-anchored at the next tick

    def steps_due(self, wall_s: float, sim_s: float) -> int:
        """Physics steps to run now so that sim time keeps the asked pace (if it can)."""
        if self.anchor is None:
            self.anchor = (wall_s, sim_s)
        wall0, sim0 = self.anchor
        owed = sim0 + self.real_time_factor * (wall_s - wall0) - sim_s
        if owed > self.max_lag_s:
            # Too slow for the asked pace: the pace moves, sim time does not jump.
            self.overruns += 0 if self.lagging else 1
            self.lagging = True
            self.behind_target_s += owed - self.max_lag_s
            self.anchor = (wall_s - self.max_lag_s / self.real_time_factor, sim_s)
            owed = self.max_lag_s
        elif owed < 0.5 * self.max_lag_s:
            self.lagging = False
        # the small slack keeps float round-off from dropping a due step
        return max(0, int(math.floor(min(owed, self.max_batch_s) / self.dt + 1e-6)))

    def record(self, wall_s: float, sim_s: float, busy_s: float) -> None:
        """After a batch: wall time now, sim time now, wall time the batch took (s)."""
        self._history.append((wall_s, sim_s, busy_s))
        while len(self._history) > 2 and self._history[1][0] <= wall_s - self.window_s:
            self._history.popleft()

    @property
    def measured_real_time_factor(self) -> float:
        """Simulated s per wall s over the window (NaN until two batches)."""
        if len(self._history) < 2:
            return math.nan
        (w0, s0, _), (w1, s1, _) = self._history[0], self._history[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else math.nan

    @property
    def load(self) -> float:
        """Fraction of wall time spent in physics batches over the window (NaN at first)."""
        if len(self._history) < 2:
            return math.nan
        span = self._history[-1][0] - self._history[0][0]
        busy = sum(entry[2] for entry in list(self._history)[1:])
        return busy / span if span > 0 else math.nan
