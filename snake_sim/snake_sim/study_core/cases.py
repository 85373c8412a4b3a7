"""One simulation the study asks for, as a hashable value: robot, ground, gait, integrator.

A :class:`RolloutCase` is all a rollout depends on, so its hash keys the result
cache and two equal cases always give the same figures. The averaging rule is
the dynamics core's: skip ``skip_periods`` gait periods (the start-up
transient), then average over ``periods`` whole periods; so the simulated time
is ``(skip_periods + periods) * 2*pi/omega`` and scales with the gait, which
keeps the figures smooth functions of omega (a fixed duration would add or
drop a period in steps).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math

from snake_description.description import Surface

MODES = ('servo', 'kinematic')


@dataclasses.dataclass(frozen=True)
class RolloutCase:
    """SI units: m, kg, 1/s, rad, rad/s, s."""
    n_links: int
    link_length: float
    link_mass: float
    c_t: float
    c_n: float
    alpha: float
    beta: float
    gamma: float
    omega: float
    mu_t: float = 0.0
    mu_n: float = 0.0
    friction: str = 'viscous'
    paper_torque: bool = False
    mode: str = 'servo'
    dt: float = 1e-3
    periods: int = 3
    skip_periods: int = 2

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        if not (self.omega > 0 and math.isfinite(self.omega)):
            raise ValueError(f'omega must be > 0 rad/s for a periodic rollout, got {self.omega!r}')
        if self.periods < 1 or self.skip_periods < 2:
            raise ValueError(f'need periods >= 1 and skip_periods >= 2 (the core minimum), '
                             f'got {self.periods}, {self.skip_periods}')

    @classmethod
    def from_description(cls, description, surface: Surface, gait, **options) -> RolloutCase:
        """A case for a ``SnakeDescription`` on a ``Surface`` with ``SerpenoidParams`` ``gait``."""
        link = description.link
        return cls(n_links=description.n_links, link_length=link.length, link_mass=link.mass,
                   c_t=surface.c_t, c_n=surface.c_n, mu_t=surface.mu_t, mu_n=surface.mu_n,
                   alpha=gait.alpha, beta=gait.beta, gamma=gait.gamma, omega=gait.omega,
                   **options)

    @property
    def period_s(self) -> float:
        return 2.0 * math.pi / self.omega

    @property
    def duration_s(self) -> float:
        """s of simulated time: transient plus the averaged periods."""
        return (self.skip_periods + self.periods) * self.period_s

    @property
    def total_mass(self) -> float:
        return self.n_links * self.link_mass

    def with_gait(self, **changes) -> RolloutCase:
        return dataclasses.replace(self, **changes)

    def batch_key(self) -> tuple:
        """Cases with equal batch keys can share one batched rollout (model, stepping, duration)."""
        return (self.n_links, self.link_length, self.link_mass, self.c_t, self.c_n, self.mu_t,
                self.mu_n, self.friction, self.paper_torque, self.mode, self.dt,
                self.skip_periods, round(self.duration_s, 9))

    def key(self, salt: str = '') -> str:
        """Hex SHA-256 of the case (and ``salt``, e.g. the core's code hash)."""
        text = json.dumps({'case': dataclasses.asdict(self), 'salt': salt}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()
