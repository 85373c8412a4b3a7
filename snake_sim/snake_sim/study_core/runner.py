"""Parallel map for the study: all local cores (process pool) or a Dask cluster.

``ParallelMap.map(fn, items)`` returns ``[fn(item) for item in items]`` in
order, computed by worker processes, with a tqdm progress bar on stderr. The
work split (which items travel together) is decided by the caller, never by
the executor, so a sweep gives bit-identical numbers locally and on Dask.
``fn`` and the items must be picklable (module-level functions, dataclasses).
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import sys
from typing import Callable, Sequence

from tqdm import tqdm


class ParallelMap:
    """workers: local processes (default: all cores; 1 runs in this process).

    scheduler: a Dask scheduler address (``tcp://host:port``); when given, the
    items run on that cluster's workers instead of a local pool.
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None,
                 progress: bool = True):
        if workers is not None and workers < 1:
            raise ValueError(f'workers must be >= 1, got {workers}')
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.progress = progress
        self._pool = None
        self._client = None

    def __enter__(self) -> ParallelMap:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    @property
    def where(self) -> str:
        return f'dask {self.scheduler}' if self.scheduler else f'{self.workers} local process(es)'

    def map(self, fn: Callable, items: Sequence, desc: str = 'rollouts', unit: str = 'task',
            weights: Sequence[int] | None = None) -> list:
        """``[fn(i) for i in items]``; ``weights`` (e.g. rollouts per item) scale the progress bar."""
        items = list(items)
        weights = list(weights) if weights is not None else [1] * len(items)
        results = [None] * len(items)
        with tqdm(total=sum(weights), desc=desc, unit=unit, file=sys.stderr,
                  disable=not self.progress or len(items) < 2, leave=False) as bar:
            for index, value in self._run(fn, items):
                results[index] = value
                bar.update(weights[index])
        return results

    def _run(self, fn, items):
        """Yield (index, result) as items finish."""
        if self.scheduler:
            yield from self._run_dask(fn, items)
        elif self.workers == 1 or len(items) <= 1:
            for index, item in enumerate(items):
                yield index, fn(item)
        else:
            pool = self._local_pool()
            futures = {pool.submit(fn, item): index for index, item in enumerate(items)}
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()

    def _local_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._pool is None:
            # 'fork': workers start in milliseconds with everything imported; the
            # work is pure NumPy, which is fork-safe.
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context('fork'))
        return self._pool

    def _run_dask(self, fn, items):
        from dask.distributed import Client, as_completed
        if self._client is None:
            self._client = Client(self.scheduler, timeout='20s')
        futures = self._client.map(fn, items, pure=False)
        index_of = {future.key: index for index, future in enumerate(futures)}
        for future in as_completed(futures):
            yield index_of[future.key], future.result()
