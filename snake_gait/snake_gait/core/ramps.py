"""A running serpenoid gait whose parameters change smoothly, with exact derivatives.

ROS-free. Every time-varying quantity of the gait is C2 in time and the
published (q, dq, ddq) are its exact derivatives:

- The phase of joint 1 is integrated (``phase += integral of omega dt`` over
  each step, exactly), so a new omega never makes the joints jump.
- alpha, beta, gamma (slew limit ``amplitude_rate``, rad/s), omega
  (``omega_rate``, rad/s^2) and the start/stop envelope e (0 = straight pose,
  1 = full gait) each follow ``x = B_w(B_w(r))``: r, the raw reference, moves
  in a straight line at the rate limit towards the target (re-planned from
  where it is whenever the target changes) and B_w is the trailing moving
  average over w seconds (``SLEW_SMOOTHING_S``; ``ramp_time/4`` for e, whose
  raw rate is ``2/ramp_time``). Hence x is C2 and exactly:
  ``x' = (B_w r(t) - B_w r(t-w))/w``, ``x'' = (r(t) - 2 r(t-w) + r(t-2w))/w^2``;
  |x'| <= the rate limit (an average of r'), |x''| <= 2*rate/w (rate/w from
  rest), and x never overshoots (an average of values between old and new
  targets). A change of D from rest takes |D|/rate + 2w; the start and stop
  ramps take exactly ``ramp_time``.
- q_i = e*(2*alpha*sin(theta_i) + gamma), theta_i = phase + (i-1)*beta, is
  differentiated with the product and chain rules (:func:`serpenoid_at_phase`
  with each joint's phase rate omega + (i-1)*beta'), so dq = d(q)/dt and
  ddq = d(dq)/dt at every instant, through every slew and ramp; ddq is
  continuous, its own derivative jumps where a raw reference turns.
- :meth:`GaitGenerator.sample` evaluates the same closed form at now + times:
  the points of a message are the generator's future, slews and ramps
  included, and unless the target changes later steps land on them exactly
  (to rounding), whatever the step sizes.
- Only where a joint is cut to the joint limit does the contract break: the
  clamped reference holds (dq = ddq = 0) and has a kink where clamping starts.
- With a ``velocity_limit``, a slew of the shape is slowed (below
  ``amplitude_rate``) so that its own terms keep every joint's velocity reference
  inside the limit: |dq_i| <= 2 A (W + (n-1) |beta'|) + 2 |alpha'| + |gamma'|,
  A and W the largest alpha and |omega| on the way. A beta slew adds
  2 alpha (i-1) beta' to joint i: at 0.5 rad/s with alpha 0.7 that is 4.9 rad/s
  at the head of a nine-link snake, and the gait tuner's beta changes published
  7.5 rad/s against a 6 rad/s servo before this. (Not the start/stop envelope:
  its term is at most 2 (2 alpha + |gamma|) / ramp_time.)
"""
from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from .serpenoid import SerpenoidParams, serpenoid_at_phase

# s, width of each of the two moving averages that smooth a slew of alpha,
# beta, gamma or omega: a slew lasts 2*SLEW_SMOOTHING_S longer than |D|/rate and
# its second derivative stays within 2*rate/SLEW_SMOOTHING_S.
SLEW_SMOOTHING_S = 0.2
# Slowest shape slew, as a fraction of amplitude_rate, when the gait's endpoints leave
# no velocity headroom at all (the slew then adds as little as it can).
MIN_RATE_FRACTION = 0.05
# s, a slew counts as finished this close to its end (against rounding of the
# summed step sizes); the remaining difference is ~rate*(1e-9 s)^3/w^2.
_SETTLE_EPS_S = 1e-9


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
    dq: np.ndarray      # rad/s, d(q)/dt
    ddq: np.ndarray     # rad/s^2, d(dq)/dt
    clamped: bool       # True if any position was cut to the joint limit


def _kink_response(u, w: float):
    """A unit change of the raw slope at u = 0, seen through B_w(B_w(.)).

    u: s since the change (array). Returns (P, R, K, k): R the response (s),
    K = R' (the triangular kernel's distribution, 0..1), k = R'' (the kernel,
    1/s) and P its antiderivative (s^2), all 0 for u <= 0; for u >= 2w,
    R = u - w, K = 1, k = 0.
    """
    x = np.maximum(np.asarray(u, dtype=float) / w, 0.0)
    y = np.clip(2.0 - x, 0.0, 1.0)            # 1 - (x - 1) on the falling side
    rising = x <= 1.0
    k = np.where(rising, x, y) / w
    K = np.where(rising, 0.5 * x * x, 1.0 - 0.5 * y * y)
    R = w * np.where(rising, x ** 3 / 6.0, x - 1.0 + y ** 3 / 6.0)
    P = w * w * np.where(rising, x ** 4 / 24.0, 0.5 * (x - 1.0) ** 2 + (2.0 - y ** 4) / 24.0)
    return P, R, K, k


class _Slew:
    """One gait parameter slewing to its target, C2 in time (see the module docstring).

    The raw reference is r(t) = r0 + s*(t - t0) + sum_j c_j*max(t - t_j, 0) and
    the smoothed value x(t) = x0 + s*(t - t0) + sum_j c_j*R_wj(t - t_j): each
    slope change c_j at t_j enters x through :func:`_kink_response`. A change
    2*w_j in the past has become linear and is folded into (r0, x0, s).
    """

    def __init__(self, value: float, rate: float, window: float):
        self.rate = rate          # unit/s, limit of |r'|
        self.window = window      # s, w of the slope changes planned from now on
        self.target = value
        self._t0 = 0.0
        self._r0 = self._x0 = value
        self._slope = 0.0
        self._kinks: list[tuple[float, float, float]] = []   # (t_j s, c_j, w_j s)

    def settle_time(self) -> float:
        """s, when x reaches the target for good (-inf if it is there)."""
        return max((t + 2.0 * w for t, _, w in self._kinks), default=-math.inf)

    def settled(self, t: float) -> bool:
        return t >= self.settle_time() - _SETTLE_EPS_S

    def retarget(self, t: float, target: float) -> None:
        """From time t, move the raw reference straight to ``target`` at ``rate``."""
        self.target = target
        self._kinks = [kink for kink in self._kinks if kink[0] <= t]   # drop the old plan
        value, slope = self._r0 + self._slope * (t - self._t0), self._slope
        for t_j, c_j, _ in self._kinks:
            value += c_j * (t - t_j)
            slope += c_j
        distance = target - value
        if abs(distance) <= 1e-12:
            distance = 0.0
        new_slope = math.copysign(self.rate, distance) if distance else 0.0
        if new_slope != slope:
            self._kinks.append((t, new_slope - slope, self.window))
        if distance:
            self._kinks.append((t + abs(distance) / self.rate, -new_slope, self.window))

    def retire(self, t: float) -> None:
        """Fold the slope changes that are linear from t on into the affine part."""
        self._r0 += self._slope * (t - self._t0)
        self._x0 += self._slope * (t - self._t0)
        self._t0 = t
        keep = []
        for t_j, c_j, w_j in self._kinks:
            if t_j + 2.0 * w_j <= t + _SETTLE_EPS_S:
                self._r0 += c_j * (t - t_j)
                self._x0 += c_j * (t - t_j - w_j)
                self._slope += c_j
            else:
                keep.append((t_j, c_j, w_j))
        self._kinks = keep
        if not keep:   # the plan is complete: at the target, at rest (exactly)
            self._r0 = self._x0 = self.target
            self._slope = 0.0

    def evaluate(self, t):
        """(x, x', x'') at times t (s, array)."""
        t = np.asarray(t, dtype=float)
        x = self._x0 + self._slope * (t - self._t0)
        dx = np.full_like(t, self._slope)
        ddx = np.zeros_like(t)
        for t_j, c_j, w_j in self._kinks:
            _, R, K, k = _kink_response(t - t_j, w_j)
            x, dx, ddx = x + c_j * R, dx + c_j * K, ddx + c_j * k
        done = t >= self.settle_time() - _SETTLE_EPS_S
        return (np.where(done, self.target, x), np.where(done, 0.0, dx),
                np.where(done, 0.0, ddx))

    def integral(self, t1, t2):
        """Integral of x dt from t1 to t2 (s, arrays): exact for the closed form."""
        t1, t2 = np.asarray(t1, dtype=float), np.asarray(t2, dtype=float)
        total = (self._x0 * (t2 - t1)
                 + 0.5 * self._slope * ((t2 - self._t0) ** 2 - (t1 - self._t0) ** 2))
        for t_j, c_j, w_j in self._kinks:
            total = total + c_j * (_kink_response(t2 - t_j, w_j)[0]
                                   - _kink_response(t1 - t_j, w_j)[0])
        return total


class GaitGenerator:
    """Serpenoid reference generator with phase continuity, C2 slews and exact derivatives.

    n_joints: number of joints (links - 1).
    position_limit: rad, symmetric joint limit; references are clamped to it.
    amplitude_rate: rad/s, slew limit for alpha, beta and gamma.
    omega_rate: rad/s^2, slew limit for omega.
    ramp_time: s, duration of the start and stop envelopes.
    The three may be changed at run time; a slew under way is re-planned at once.
    velocity_limit: rad/s, shape slews are slowed to keep the velocity references
    inside it (module docstring); inf: ``amplitude_rate`` always.
    """

    def __init__(self, n_joints: int, params: SerpenoidParams, *, position_limit: float,
                 amplitude_rate: float, omega_rate: float, ramp_time: float,
                 velocity_limit: float = math.inf):
        if n_joints < 1:
            raise ValueError(f'n_joints must be >= 1, got {n_joints}')
        for name, value in (('position_limit', position_limit),
                            ('amplitude_rate', amplitude_rate), ('omega_rate', omega_rate),
                            ('ramp_time', ramp_time)):
            _check_positive(name, value)
        if not velocity_limit > 0:
            raise ValueError(f'velocity_limit must be > 0, got {velocity_limit}')
        self.n_joints = n_joints
        self.position_limit = position_limit
        self.velocity_limit = velocity_limit
        self._amplitude_rate = amplitude_rate
        self._omega_rate = omega_rate
        self._ramp_time = ramp_time
        self._target = params
        self.phase = 0.0           # rad, phase of joint 1
        self._t = 0.0              # s, generator time: the sum of the steps
        self._enabled = False
        self._shape = {name: _Slew(getattr(params, name), amplitude_rate, SLEW_SMOOTHING_S)
                       for name in ('alpha', 'beta', 'gamma')}
        self._omega = _Slew(params.omega, omega_rate, SLEW_SMOOTHING_S)
        self._envelope = _Slew(0.0, 2.0 / ramp_time, ramp_time / 4.0)

    # -- configuration ----------------------------------------------------
    @property
    def amplitude_rate(self) -> float:
        """rad/s, slew limit of alpha, beta and gamma."""
        return self._amplitude_rate

    @amplitude_rate.setter
    def amplitude_rate(self, value: float) -> None:
        _check_positive('amplitude_rate', value)
        if value != self._amplitude_rate:
            self._amplitude_rate = value
            self._plan_shape(self._target)

    @property
    def omega_rate(self) -> float:
        """rad/s^2, slew limit of omega."""
        return self._omega_rate

    @omega_rate.setter
    def omega_rate(self, value: float) -> None:
        _check_positive('omega_rate', value)
        if value != self._omega_rate:
            self._omega_rate = value
            self._omega.rate = value
            self._omega.retarget(self._t, self._omega.target)

    @property
    def ramp_time(self) -> float:
        """s, duration of a full start or stop ramp from rest."""
        return self._ramp_time

    @ramp_time.setter
    def ramp_time(self, value: float) -> None:
        _check_positive('ramp_time', value)
        if value != self._ramp_time:
            self._ramp_time = value
            self._envelope.rate, self._envelope.window = 2.0 / value, value / 4.0
            self._envelope.retarget(self._t, self._envelope.target)

    # -- state ------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def state(self) -> GaitState:
        settled = self._envelope.settled(self._t)
        if self._enabled:
            return GaitState.RUNNING if settled else GaitState.STARTING
        return GaitState.STOPPED if settled else GaitState.STOPPING

    @property
    def envelope(self) -> float:
        """0 (straight pose) .. 1 (full gait), now."""
        return float(np.clip(self._envelope.evaluate(self._t)[0], 0.0, 1.0))

    @property
    def current(self) -> SerpenoidParams:
        """The slewing shape now, envelope not applied."""
        alpha, beta, gamma = (float(s.evaluate(self._t)[0]) for s in self._shape.values())
        return SerpenoidParams(alpha=max(alpha, 0.0), beta=beta, gamma=gamma,
                               omega=float(self._omega.evaluate(self._t)[0]))

    @property
    def target(self) -> SerpenoidParams:
        return self._target

    @target.setter
    def target(self, params: SerpenoidParams) -> None:
        self.set_target(params)

    # -- commands ---------------------------------------------------------
    def set_target(self, params: SerpenoidParams) -> None:
        """New gait parameters; reached gradually (slews planned from now)."""
        self._target = params
        if params.omega != self._omega.target:
            self._omega.retarget(self._t, params.omega)
        self._plan_shape(params)

    def _plan_shape(self, params: SerpenoidParams) -> None:
        """(Re-)plan the alpha, beta, gamma slews to ``params`` from now at rates that
        keep the slew terms of dq inside ``velocity_limit`` (module docstring)."""
        t = self._t
        moving = {name: not (slew.settled(t) and getattr(params, name) == slew.target)
                  for name, slew in self._shape.items()}
        rate = self._amplitude_rate
        if any(moving.values()) and math.isfinite(self.velocity_limit):
            alpha = self._shape['alpha']
            top_alpha = max(float(alpha.evaluate(t)[0]), alpha.target, params.alpha)
            top_omega = max(abs(float(self._omega.evaluate(t)[0])), abs(self._omega.target),
                            abs(params.omega))
            headroom = self.velocity_limit - 2.0 * top_alpha * top_omega
            per_rate = (2.0 * top_alpha * (self.n_joints - 1) * moving['beta']
                        + 2.0 * moving['alpha'] + 1.0 * moving['gamma'])
            fraction = headroom / (per_rate * rate) if per_rate > 0 else 1.0
            rate *= min(1.0, max(MIN_RATE_FRACTION, fraction))
        for name, slew in self._shape.items():
            if moving[name] and (slew.rate != rate or getattr(params, name) != slew.target):
                slew.rate = rate
                slew.retarget(t, getattr(params, name))

    def enable(self, on: bool) -> None:
        """Start (ramp up from straight) or stop (ramp down to straight)."""
        self._enabled = bool(on)
        level = 1.0 if self._enabled else 0.0
        if level != self._envelope.target:
            self._envelope.retarget(self._t, level)

    def step(self, dt: float) -> None:
        """Advance the generator by dt seconds."""
        if dt < 0:
            raise ValueError(f'dt must be >= 0, got {dt}')
        if self._enabled or not self._envelope.settled(self._t):
            self.phase += float(self._omega.integral(self._t, self._t + dt))
        self._t += dt
        for slew in (*self._shape.values(), self._omega, self._envelope):
            slew.retire(self._t)

    def sample(self, times) -> GaitSample:
        """References at ``times`` (s from now, shape (T,)): the generator's own future.

        Slews and ramps under way continue inside the horizon exactly as later
        steps will follow them (until the target changes).
        """
        times = np.asarray(times, dtype=float)
        t = self._t + times
        (alpha, d_alpha, dd_alpha), (beta, d_beta, dd_beta), (gamma, d_gamma, dd_gamma) = (
            s.evaluate(t) for s in self._shape.values())
        omega, d_omega, _ = self._omega.evaluate(t)
        e, de, dde = self._envelope.evaluate(t)
        phase = self.phase + self._omega.integral(self._t, t)
        k = np.arange(self.n_joints)        # i - 1 for joints i = 1 .. n_joints
        q, dq, ddq = serpenoid_at_phase(
            _column(phase) + k * _column(beta),
            _column(e * alpha), _column(e * gamma),
            _column(omega) + k * _column(d_beta),
            alpha_rate=_column(de * alpha + e * d_alpha),
            gamma_rate=_column(de * gamma + e * d_gamma),
            alpha_accel=_column(dde * alpha + 2.0 * de * d_alpha + e * dd_alpha),
            gamma_accel=_column(dde * gamma + 2.0 * de * d_gamma + e * dd_gamma),
            omega_rate=_column(d_omega) + k * _column(dd_beta))
        limit = self.position_limit
        at_limit = np.abs(q) > limit
        clamped = bool(np.any(at_limit))
        if clamped:
            q = np.clip(q, -limit, limit)
            dq = np.where(at_limit, 0.0, dq)
            ddq = np.where(at_limit, 0.0, ddq)
        return GaitSample(times=times, q=q, dq=dq, ddq=ddq, clamped=clamped)


def stream_first_points(generator: GaitGenerator, duration_s: float, points_per_s: float):
    """(times s, q rad (K, n), dq rad/s (K, n)): the generator's current point, stepped
    ``points_per_s`` times a second for ``duration_s``, as a trajectory streamer takes it."""
    times = np.arange(int(duration_s * points_per_s) + 1) / points_per_s
    sample = generator.sample(times)      # equal to stepping point by point, far cheaper
    generator.step(float(times[-1]))
    return times, np.array(sample.q), np.array(sample.dq)


def _column(x: np.ndarray) -> np.ndarray:
    """(T,) -> (T, 1), to broadcast over the joints."""
    return x[:, None]


def _check_positive(name: str, value: float) -> None:
    if not value > 0 or not math.isfinite(value):
        raise ValueError(f'{name} must be > 0 and finite, got {value}')
