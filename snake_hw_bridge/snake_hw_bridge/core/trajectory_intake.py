"""Trajectory messages prepared on a worker thread, off the control loop (ROS-free).

Turning a message into a validated :class:`~.trajectory.Trajectory` (the
message conversion and :func:`~.trajectory.make_trajectory`) can take
milliseconds; done in the executor thread it delays the control cycle, and
so SYNC. Here a job is handed over with :meth:`TrajectoryIntake.submit` and
prepared on the worker; :meth:`TrajectoryIntake.take` (the control step)
collects the results in arrival order. One job waits at most: a newer one
replaces it (counted in ``superseded``), as the depth-1 subscription would.
The worker makes no ROS call. Python threads share the GIL, which is why the
point count is bounded before a job is submitted (MAX_TRAJECTORY_POINTS).
"""
from __future__ import annotations

import collections
import threading
from typing import Callable

from .trajectory import Trajectory, TrajectoryRejected

JOIN_TIMEOUT_S = 2.0


class TrajectoryIntake:
    """prepare(job) -> Trajectory, raising TrajectoryRejected; run on the worker thread."""

    def __init__(self, prepare: Callable[[object], Trajectory], name: str = 'trajectory-intake'):
        self._prepare = prepare
        self._changed = threading.Condition()
        self._job = None
        self._busy = False
        self._closed = False
        self._results: collections.deque = collections.deque()
        self.superseded = 0
        self.errors = 0              # prepare raised something other than TrajectoryRejected
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job) -> None:
        """Queue ``job`` for the worker (replacing one not started yet)."""
        with self._changed:
            if self._job is not None:
                self.superseded += 1
            self._job = job
            self._changed.notify_all()

    def take(self) -> list:
        """Results since the last call, oldest first: (job, Trajectory or TrajectoryRejected)."""
        with self._changed:
            results = list(self._results)
            self._results.clear()
            return results

    def idle(self) -> bool:
        """True when no job waits or is being prepared (results may wait to be taken)."""
        with self._changed:
            return self._job is None and not self._busy

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until :meth:`idle` (tests, shutdown); False at the deadline."""
        with self._changed:
            return self._changed.wait_for(lambda: self._job is None and not self._busy,
                                          timeout_s)

    def close(self) -> None:
        """Stop the worker (a job being prepared finishes first); safe to call twice."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(JOIN_TIMEOUT_S)

    def _run(self) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._job is not None or self._closed)
                if self._closed:
                    return
                job, self._job, self._busy = self._job, None, True
            try:
                result = self._prepare(job)
            except TrajectoryRejected as exc:
                result = exc
            except Exception as exc:      # a bug or a malformed message: reject, keep running
                self.errors += 1
                result = TrajectoryRejected(f'cannot convert the message: '
                                            f'{type(exc).__name__}: {exc}')
            with self._changed:
                self._results.append((job, result))
                self._busy = False
                self._changed.notify_all()
