"""Rollouts for the study: a batch of :class:`RolloutCase` -> averaged figures per case.

A thin adapter over the dynamics core's ``rollout_batch`` (fixed-step,
batched; the averaging rule is the core's: whole periods after the transient,
see ``snake_sim.core.energy``). The robot comes from the description with the
case's number of links, link length and mass (inertia as a uniform box), so
servo gains and limits are the testbed's.
"""
from __future__ import annotations

import functools

import numpy as np

from snake_description.description import Surface, load_description
from snake_sim.core.rollout import rollout_batch

from .cases import RolloutCase


@functools.lru_cache(maxsize=32)
def _description(n_links: int, link_length: float, link_mass: float):
    return load_description().with_overrides(n_links=n_links, length=link_length, mass=link_mass)


def evaluate_batch(cases) -> list[dict]:
    """Averaged figures of every case, in order; all cases share ``batch_key`` and duration."""
    cases = list(cases)
    if not cases:
        return []
    first: RolloutCase = cases[0]
    if len({c.batch_key() for c in cases}) != 1:
        raise ValueError('a batch must share model, ground, stepping and duration')
    description = _description(first.n_links, first.link_length, first.link_mass)
    surface = Surface('study', first.c_t, first.c_n, first.mu_t, first.mu_n)
    params = np.array([(c.alpha, c.beta, c.gamma, c.omega) for c in cases])
    # The core runs whole steps covering the duration and averages exactly `periods` periods.
    summary = rollout_batch(description, params, surface, first.duration_s, first.dt, mode=first.mode,
                            friction=first.friction, paper_torque=first.paper_torque,
                            skip_periods=first.skip_periods)
    return [{key: _plain(value, b) for key, value in summary.items() if key != 'wall_time'}
            for b in range(len(cases))]


def _plain(value, index: int):
    item = np.asarray(value)[index]
    return int(item) if item.dtype.kind == 'i' else float(item)
