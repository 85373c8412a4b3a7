"""Cached, batched, parallel evaluation of many rollout cases.

:class:`Evaluator` is what the study's sweeps and the optimiser call: it
answers a list of :class:`RolloutCase` from the cache where it can, groups the
rest by ``batch_key`` into batches of ``batch_size`` (in input order, so the
split never depends on the executor), runs the batches through a
:class:`ParallelMap` and stores the answers.
"""
from __future__ import annotations

from typing import Sequence

from .cache import NullCache, code_fingerprint
from .cases import RolloutCase
from .rollouts import evaluate_batch
from .runner import ParallelMap

DEFAULT_BATCH_SIZE = 8


class Evaluator:
    def __init__(self, pmap: ParallelMap | None = None, cache=None,
                 batch_size: int = DEFAULT_BATCH_SIZE):
        if batch_size < 1:
            raise ValueError(f'batch_size must be >= 1, got {batch_size}')
        self.pmap = pmap or ParallelMap(workers=1, progress=False)
        self.cache = cache if cache is not None else NullCache()
        self.batch_size = batch_size
        self.rollouts_run = 0

    def __call__(self, cases: Sequence[RolloutCase], desc: str = 'rollouts') -> list[dict]:
        """Figures of every case, in order."""
        salt = code_fingerprint()
        keys = [case.key(salt) for case in cases]
        found = {}
        missing = {}
        for key, case in zip(keys, cases):
            if key in found or key in missing:
                continue
            value = self.cache.get(key)
            if value is None:
                missing[key] = case
            else:
                found[key] = value
        batches = self._batches(list(missing.items()))
        outputs = self.pmap.map(_evaluate_keyed, batches, desc=desc, unit='rollout',
                                weights=[len(b) for b in batches])
        for batch_result in outputs:
            for key, value in batch_result:
                self.cache.put(key, value)
                found[key] = value
        self.rollouts_run += len(missing)
        return [found[key] for key in keys]

    def _batches(self, items):
        groups: dict[tuple, list] = {}
        for key, case in items:
            groups.setdefault(case.batch_key(), []).append((key, case))
        batches = []
        for group in groups.values():
            for start in range(0, len(group), self.batch_size):
                batches.append(group[start:start + self.batch_size])
        return batches


def _evaluate_keyed(batch):
    """Worker side: [(key, case)] -> [(key, figures)]."""
    results = evaluate_batch([case for _, case in batch])
    return [(key, _plain(value)) for (key, _), value in zip(batch, results)]


def _plain(figures: dict) -> dict:
    """JSON-ready: NumPy scalars to Python floats/ints."""
    return {k: (v.item() if hasattr(v, 'item') else v) for k, v in figures.items()}


class EvaluatorFactory:
    """Picklable recipe for an in-process :class:`Evaluator` (for tasks run by worker processes)."""

    def __init__(self, cache_root: str | None, batch_size: int = DEFAULT_BATCH_SIZE):
        self.cache_root = cache_root
        self.batch_size = batch_size

    def __call__(self) -> Evaluator:
        from .cache import ResultCache
        cache = ResultCache(self.cache_root) if self.cache_root else NullCache()
        return Evaluator(ParallelMap(workers=1, progress=False), cache=cache,
                         batch_size=self.batch_size)
