"""Validated settings of the gait node, independent of ROS.

The node hands the whole candidate parameter set here on every change; a
``ValueError`` carries the reason the node returns to the caller, so the rules
live in one tested place instead of in callbacks.
"""
from __future__ import annotations

import dataclasses
import math

from snake_description.trajectory_rules import MAX_TRAJECTORY_POINTS

from .serpenoid import SerpenoidParams

SHAPE_MODES = ('alpha_beta_gamma', 'abc')
GAIT_MODES = ('manual', 'efficient')


@dataclasses.dataclass(frozen=True)
class GaitSettings:
    """What the gait node's parameters mean (SI units).

    shape_mode: 'alpha_beta_gamma' uses alpha, beta, gamma directly; 'abc'
        derives them from a, b, c by the paper's Eq. 2 with n = number of links.
    alpha, beta, gamma: rad; omega: rad/s (negative reverses the wave).
    a: rad, b: rad, c: rad (Eq. 2 totals over the body).
    rate_hz: trajectory messages per second; horizon_s: time the points of one
        message cover; horizon_points: points per message (>= 2).
    ramp_time_s: start/stop envelope; amplitude_rate: rad/s slew of alpha,
        beta, gamma; omega_rate: rad/s^2 slew of omega.
    cmd_vel_timeout_s: a /cmd_vel older than this stops the wave (omega -> 0).
    gait_mode: 'manual' (the parameters above choose the gait) or 'efficient'
        (the energy study's gait map chooses alpha, beta, omega for the target
        speed on ``surface``: /cmd_vel linear.x while fresh, else target_speed).
    target_speed: m/s, forward speed in efficient mode without a fresh /cmd_vel.
    surface: a surface name of the description ('' = its default).
    follow_terrain: efficient mode takes C_T/C_N from the terrain estimator's fresh,
        good estimates instead of ``surface``'s.
    terrain_timeout_s: s after the last good estimate that it stops counting (the
        surface's ratio again).
    terrain_hysteresis: relative change of the estimated C_T/C_N from the one the gait
        was chosen for that re-targets it (smaller changes keep the gait).
    """
    shape_mode: str
    alpha: float
    beta: float
    gamma: float
    omega: float
    a: float
    b: float
    c: float
    rate_hz: float
    horizon_s: float
    horizon_points: int
    ramp_time_s: float
    amplitude_rate: float
    omega_rate: float
    cmd_vel_timeout_s: float
    autostart: bool
    gait_mode: str = 'manual'
    target_speed: float = 0.0
    surface: str = ''
    follow_terrain: bool = True
    terrain_timeout_s: float = 30.0
    terrain_hysteresis: float = 0.25

    @classmethod
    def from_mapping(cls, values: dict, *, n_links: int, position_limit: float,
                     max_omega: float) -> 'GaitSettings':
        """Build and check; raise ValueError naming the offending parameter."""
        fields = {f.name for f in dataclasses.fields(cls)} & (set(values) | cls._required())
        missing = cls._required() - set(values)
        if missing:
            raise ValueError(f'missing parameters: {sorted(missing)}')
        settings = cls(**{k: values[k] for k in fields})
        settings._check(n_links=n_links, position_limit=position_limit, max_omega=max_omega)
        return settings

    @classmethod
    def _required(cls) -> set:
        return {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING}

    def _check(self, *, n_links: int, position_limit: float, max_omega: float) -> None:
        for name in ('alpha', 'beta', 'gamma', 'omega', 'a', 'b', 'c', 'rate_hz', 'horizon_s',
                     'ramp_time_s', 'amplitude_rate', 'omega_rate', 'cmd_vel_timeout_s',
                     'terrain_timeout_s', 'terrain_hysteresis'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value}')
        if self.gait_mode not in GAIT_MODES:
            raise ValueError(f'gait_mode must be one of {GAIT_MODES}, got {self.gait_mode!r}')
        if not math.isfinite(self.target_speed):
            raise ValueError(f'target_speed must be finite, got {self.target_speed}')
        if not isinstance(self.follow_terrain, bool):
            raise ValueError(f'follow_terrain must be true or false, got {self.follow_terrain!r}')
        _in_range('terrain_timeout_s', self.terrain_timeout_s, 0.0, math.inf, low_open=True)
        _in_range('terrain_hysteresis', self.terrain_hysteresis, 0.0, 10.0)
        if self.shape_mode not in SHAPE_MODES:
            raise ValueError(f'shape_mode must be one of {SHAPE_MODES}, got {self.shape_mode!r}')
        _in_range('rate_hz', self.rate_hz, 0.0, 1000.0, low_open=True)
        _in_range('horizon_s', self.horizon_s, 0.0, 10.0, low_open=True)
        # The bridge and the sim refuse longer trajectories (one rule, trajectory_rules).
        if not 2 <= self.horizon_points <= MAX_TRAJECTORY_POINTS:
            raise ValueError(f'horizon_points must be in [2, {MAX_TRAJECTORY_POINTS}] (what the '
                             f'bridge and the sim accept), got {self.horizon_points}')
        for name in ('ramp_time_s', 'amplitude_rate', 'omega_rate', 'cmd_vel_timeout_s'):
            _in_range(name, getattr(self, name), 0.0, math.inf, low_open=True)
        _in_range('omega', self.omega, -max_omega, max_omega)
        shape = self.serpenoid(n_links)
        # The joints swing to |gamma| + 2*alpha; more than the limit would be
        # clamped flat on every cycle, which is never what a user means.
        _in_range('2*alpha + |gamma|', 2 * shape.alpha + abs(shape.gamma), 0.0, position_limit)
        _in_range('beta', shape.beta, -math.pi, math.pi)

    def serpenoid(self, n_links: int) -> SerpenoidParams:
        """The serpenoid parameters these settings select."""
        if self.shape_mode == 'abc':
            return SerpenoidParams.from_abc(self.a, self.b, self.c, n_links, self.omega)
        return SerpenoidParams(alpha=self.alpha, beta=self.beta, gamma=self.gamma,
                               omega=self.omega)


def _in_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    if value < low or value > high or (low_open and value == low):
        bracket = '(' if low_open else '['
        raise ValueError(f'{name} = {value:g} is outside {bracket}{low:g}, {high:g}]')
