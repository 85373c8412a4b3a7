"""The achieved rate of a periodic loop and its jitter (ROS-free).

Like ``ros2 topic hz`` over a window: each :meth:`LoopRate.tick` records the
interval since the previous one; :meth:`LoopRate.window` returns the figures
of the intervals since the previous call and starts a new window.
"""
from __future__ import annotations

import dataclasses
import math

# Below this fraction of the configured rate the bridge warns: rclpy timers keep
# their mean rate, so a loop more than 10 % short is not keeping up.
RATE_WARN_FRACTION = 0.9


@dataclasses.dataclass(frozen=True)
class RateFigures:
    cycles: int            # intervals in the window
    rate_hz: float         # Hz, cycles / their total time (NaN without intervals)
    jitter_s: float        # s, standard deviation of the intervals
    longest_s: float       # s, the longest interval

    def shortfall(self, configured_hz: float) -> float:
        """Fraction by which the rate is below ``configured_hz`` (0 if not below)."""
        if not self.cycles or not math.isfinite(self.rate_hz):
            return 0.0
        return max(0.0, 1.0 - self.rate_hz / configured_hz)


class LoopRate:
    def __init__(self):
        self._last_s: float | None = None
        self._reset()

    def _reset(self) -> None:
        self._n, self._sum, self._sum_sq, self._longest = 0, 0.0, 0.0, 0.0

    def tick(self, now_s: float) -> float | None:
        """Record a cycle at ``now_s`` (s); the interval since the previous one, if any."""
        last, self._last_s = self._last_s, now_s
        if last is None:
            return None
        interval = now_s - last
        self._n += 1
        self._sum += interval
        self._sum_sq += interval * interval
        self._longest = max(self._longest, interval)
        return interval

    def window(self) -> RateFigures:
        """The figures since the previous call (a new window starts)."""
        n, total = self._n, self._sum
        if n == 0 or total <= 0:
            figures = RateFigures(n, math.nan, 0.0, self._longest)
        else:
            mean = total / n
            variance = max(0.0, self._sum_sq / n - mean * mean)
            figures = RateFigures(n, n / total, math.sqrt(variance), self._longest)
        self._reset()
        return figures
