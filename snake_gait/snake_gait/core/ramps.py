"""A running serpenoid gait whose parameters can change without jumps.

The phase is integrated (``phase += omega*dt``) instead of recomputed as
``omega*t``, so a new omega never makes the joints jump; alpha, beta and gamma
slew towards their targets at a bounded rate; starting multiplies the shape by
an envelope that rises smoothly from 0 (the straight pose) to 1 over
``ramp_time``, and stopping lowers it back to 0. ROS-free.
"""
from __future__ import annotations

import dataclasses
import enum

import numpy as np

from .serpenoid import SerpenoidParams, joint_phase_offsets, serpenoid_at_phase


class GaitState(enum.Enum):
    STOPPED = 'stopped'
    STARTING = 'starting'
    RUNNING = 'running'
    STOPPING = 'stopping'


@dataclasses.dataclass(frozen=True)
class GaitSample:
    """Joint references over a horizon. Arrays have shape (len(times), n_joints)."""
    times: np.ndarray   # s from now
    q: np.ndarray       # rad
    dq: np.ndarray      # rad/s
    ddq: np.ndarray     # rad/s^2
    clamped: bool       # True if any position was cut to the joint limit


def _approach(current: float, target: float, max_step: float) -> float:
    """Move ``current`` towards ``target`` by at most ``max_step``."""
    return current + float(np.clip(target - current, -max_step, max_step))


def _smoothstep(u: float) -> tuple[float, float]:
    """(e, de/du) of 3u^2 - 2u^3 on [0, 1]: zero slope at both ends."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


class GaitGenerator:
    """Serpenoid reference generator with phase continuity and bounded slew.

    n_joints: number of joints (links - 1).
    position_limit: rad, symmetric joint limit; references are clamped to it.
    amplitude_rate: rad/s, slew limit for alpha, beta and gamma.
    omega_rate: rad/s^2, slew limit for omega.
    ramp_time: s, duration of the start and stop envelopes.
    """

    def __init__(self, n_joints: int, params: SerpenoidParams, *, position_limit: float,
                 amplitude_rate: float, omega_rate: float, ramp_time: float):
        if n_joints < 1:
            raise ValueError(f'n_joints must be >= 1, got {n_joints}')
        for name, value in (('position_limit', position_limit),
                            ('amplitude_rate', amplitude_rate), ('omega_rate', omega_rate),
                            ('ramp_time', ramp_time)):
            if not value > 0:
                raise ValueError(f'{name} must be > 0, got {value}')
        self.n_joints = n_joints
        self.position_limit = position_limit
        self.amplitude_rate = amplitude_rate
        self.omega_rate = omega_rate
        self.ramp_time = ramp_time
        self.target = params
        self.current = params      # the slewing shape, envelope not applied
        self.phase = 0.0           # rad, phase of joint 1
        self._ramp_u = 0.0         # 0..1 position along the envelope
        self._enabled = False
        self._rates = (0.0, 0.0)   # d(alpha)/dt, d(gamma)/dt during the last step

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def state(self) -> GaitState:
        if self._enabled:
            return GaitState.RUNNING if self._ramp_u >= 1.0 else GaitState.STARTING
        return GaitState.STOPPED if self._ramp_u <= 0.0 else GaitState.STOPPING

    @property
    def envelope(self) -> float:
        """0 (straight pose) .. 1 (full gait)."""
        return _smoothstep(self._ramp_u)[0]

    def set_target(self, params: SerpenoidParams) -> None:
        """New gait parameters; reached gradually by :meth:`step`."""
        self.target = params

    def enable(self, on: bool) -> None:
        """Start (ramp up from straight) or stop (ramp down to straight)."""
        self._enabled = bool(on)

    def step(self, dt: float) -> None:
        """Advance the generator by dt seconds."""
        if dt < 0:
            raise ValueError(f'dt must be >= 0, got {dt}')
        cur, tgt = self.current, self.target
        da = self.amplitude_rate * dt
        alpha = _approach(cur.alpha, tgt.alpha, da)
        gamma = _approach(cur.gamma, tgt.gamma, da)
        new = SerpenoidParams(alpha=alpha, beta=_approach(cur.beta, tgt.beta, da), gamma=gamma,
                              omega=_approach(cur.omega, tgt.omega, self.omega_rate * dt))
        if dt > 0:
            self._rates = ((alpha - cur.alpha) / dt, (gamma - cur.gamma) / dt)
        if self._ramp_u > 0.0 or self._enabled:
            # Trapezoidal phase update: exact for a linear omega slew.
            self.phase += 0.5 * (cur.omega + new.omega) * dt
        self.current = new
        du = dt / self.ramp_time
        self._ramp_u = min(1.0, self._ramp_u + du) if self._enabled else max(0.0, self._ramp_u - du)

    def sample(self, times) -> GaitSample:
        """References at ``times`` (s from now, shape (T,)), shape frozen as of now."""
        times = np.asarray(times, dtype=float)
        p = self.current
        e, de_du = _smoothstep(self._ramp_u)
        direction = 1.0 if self._enabled else -1.0
        de_dt = direction * de_du / self.ramp_time if 0.0 < self._ramp_u < 1.0 else 0.0
        alpha_rate, gamma_rate = self._rates
        phase = self.phase + p.omega * times[:, None] + joint_phase_offsets(self.n_joints, p.beta)
        q, dq, ddq = serpenoid_at_phase(phase, e * p.alpha, e * p.gamma, p.omega,
                                        alpha_rate=e * alpha_rate + de_dt * p.alpha,
                                        gamma_rate=e * gamma_rate + de_dt * p.gamma)
        limit = self.position_limit
        clamped = bool(np.any(np.abs(q) > limit))
        if clamped:
            at_limit = np.abs(q) > limit
            q = np.clip(q, -limit, limit)
            dq = np.where(at_limit, 0.0, dq)
            ddq = np.where(at_limit, 0.0, ddq)
        return GaitSample(times=times, q=q, dq=dq, ddq=ddq, clamped=clamped)
