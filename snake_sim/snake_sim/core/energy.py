"""Energy accounting: per-sample power and energy series, and their whole-period averages.

Definitions (the paper's Eq. 14-15 are garbled in print; these are derived):

* ``power_in`` P_in = sum_i tau_i dphi_i/dt (W): mechanical input power of the joints.
  ``power_positive``/``power_negative``: the sums of each joint's positive / negative
  part (W), i.e. the motoring and the braking (regenerative) power.
* ``power_loss`` P_L (W, >= 0): power dissipated by ground friction.
* ``kinetic_energy`` K_E (J): translation plus rotation of every link (plus rotor inertia).
* Energy balance: ``integral(P_in) = integral(P_L) + Delta K_E`` over the run.

Averages are taken over the whole gait periods that follow a transient of
``skip_periods`` periods (at least 2). Every figure (speed = net COM displacement
over those periods / their duration, arc speed, heading rate, turning radius, cost
of transport, tow efficiency, P_L/K_E) and the window rule are those of
:mod:`snake_energy.core.figures`, the definitions the energy monitor and the bag
report use too; the COM and body heading (mean link heading) are captured at the
window's period boundaries while the run is processed chunk by chunk.
"""
from __future__ import annotations

import math

import numpy as np

from snake_energy.core import figures

from . import chain

SERIES_KEYS = ('power_in', 'power_positive', 'power_negative', 'power_loss', 'kinetic_energy',
               'tracking_error_sq', 'com_x', 'com_y', 'com_vx', 'com_vy', 'heading', 'heading_rate')
_AVERAGED = ('power_in', 'power_positive', 'power_negative', 'power_loss', 'kinetic_energy',
             'tracking_error_sq')
# Captured at the window's period boundaries, for the locomotion figures: each with the
# series of its time derivative, for cubic Hermite interpolation between samples.
_AT_BOUNDARIES = {'com_x': 'com_vx', 'com_y': 'com_vy', 'heading': 'heading_rate'}
MIN_SKIP_PERIODS = 2


def sample_series(model, friction, z, zd, tau, q_ref, rotor_inertia: float = 0.0) -> dict:
    """The series of :data:`SERIES_KEYS` at samples of shape (...) (SI units).

    z, zd: (..., n+2) absolute state; tau: joint torques (..., n-1) in N*m;
    q_ref: the joint reference (rad, (..., n-1)) for the tracking error.
    """
    theta, omega = z[..., 2:], zd[..., 2:]
    cos, sin = np.cos(theta), np.sin(theta)
    vel = chain.link_velocities(model, zd, cos, sin)
    _, friction_power = chain.friction_force(model, friction, vel, cos, sin)
    rx, ry = chain.link_cm_positions(model, z, cos, sin)
    dphi = np.diff(omega, axis=-1)
    joint_power = tau * dphi
    heading = theta.mean(axis=-1)
    com_vx, com_vy = vel.vx.mean(axis=-1), vel.vy.mean(axis=-1)
    return {
        'power_in': joint_power.sum(axis=-1),
        'power_positive': np.maximum(joint_power, 0.0).sum(axis=-1),
        'power_negative': np.minimum(joint_power, 0.0).sum(axis=-1),
        'power_loss': -friction_power,
        'kinetic_energy': chain.kinetic_energy(model, vel)
        + 0.5 * rotor_inertia * np.sum(dphi * dphi, axis=-1),
        'tracking_error_sq': np.mean((q_ref - np.diff(theta, axis=-1)) ** 2, axis=-1),
        'com_x': rx.mean(axis=-1), 'com_y': ry.mean(axis=-1), 'com_vx': com_vx, 'com_vy': com_vy,
        'heading': heading, 'heading_rate': omega.mean(axis=-1),
    }


def averaging_window(omega, duration: float, dt: float, skip_periods: float = MIN_SKIP_PERIODS):
    """Window (start, end) in s and the whole number of periods averaged, per rollout.

    omega: rad/s, shape (B,). :func:`snake_energy.core.figures.averaging_window` over the
    run [0, duration] (whole steps of dt). With omega = 0 there is no period: the whole
    run is averaged and the period count is 0. Raises ValueError when the run is
    shorter than ``skip_periods + 1`` periods.
    """
    if skip_periods < MIN_SKIP_PERIODS:
        raise ValueError(f'skip_periods must be >= {MIN_SKIP_PERIODS}, got {skip_periods}')
    omega = np.abs(np.asarray(omega, dtype=float))
    moving = omega > 0
    period = np.where(moving, 2.0 * math.pi / np.where(moving, omega, 1.0), np.inf)
    run_end = int(round(duration / dt)) * dt
    start, end, periods = figures.averaging_window(np.zeros_like(omega), np.full_like(omega, run_end),
                                                   period, int(math.ceil(skip_periods)))
    if np.any(moving & (periods < 1)):
        worst = float(np.max(np.where(moving, (skip_periods + 1) * period, 0.0)))
        raise ValueError(f'duration {duration:g} s is too short: need at least {worst:.3g} s '
                         f'({skip_periods:g} transient periods plus one averaged period)')
    return np.atleast_1d(start), np.atleast_1d(end), np.atleast_1d(periods).astype(int)


def period_boundaries(start, end, periods):
    """s, (B, K+1): each rollout's period boundaries start, start + P, .., end (NaN-padded to
    the most periods of the batch; [start, end] for a rollout without periods)."""
    start, end, periods = (np.atleast_1d(np.asarray(x)) for x in (start, end, periods))
    count = np.maximum(periods, 1)
    k = np.arange(int(count.max()) + 1)
    step = (end - start) / count
    out = start[:, None] + step[:, None] * k
    return np.where(k <= count[:, None], out, np.nan)


class WindowAverages:
    """Accumulates integrals of the series, chunk by chunk, for B rollouts.

    start, end: s, each rollout's averaging window (B,); periods: whole periods in it
    (B,); n_steps: index of the last sample of the run; dt: s. Window integrals are
    those of the piecewise-linear interpolant of the samples (trapezoidal, exact window
    ends: the same integral as :func:`snake_energy.core.figures.window_mean`); whole-run
    energy integrals use Simpson's rule. The COM and heading are interpolated at the
    period boundaries (:func:`period_boundaries`) by cubic Hermite with their rates, so
    sampling every 10th step (batches) changes the speed by < 1e-8.
    """

    def __init__(self, start, end, n_steps: int, dt: float, periods=None):
        self.start, self.end, self.n_steps, self.dt = np.asarray(start), np.asarray(end), n_steps, dt
        batch = self.start.shape
        self.periods = np.zeros(batch, dtype=int) if periods is None else np.asarray(periods)
        self.boundaries = period_boundaries(self.start, self.end, self.periods)       # (B, K+1)
        self.at_boundaries = {key: np.full(self.boundaries.shape, np.nan) for key in _AT_BOUNDARIES}
        self.sums = {key: np.zeros(batch) for key in _AVERAGED}
        self.work_in = np.zeros(batch)
        self.work_loss = np.zeros(batch)
        self.kinetic_start = self.kinetic_end = None

    def add(self, first_index: int, series: dict, include_last: bool) -> None:
        """Samples ``first_index .. first_index + K - 1`` (series arrays (K, B)); the last one
        is skipped unless ``include_last`` (chunks share their boundary sample)."""
        count = series['power_in'].shape[0] - (0 if include_last else 1)
        index = first_index + np.arange(count)[:, None]
        window = self._window_weights(index)
        run = self._simpson(index)
        for key in _AVERAGED:
            self.sums[key] += np.sum(window * series[key][:count], axis=0)
        self.work_in += np.sum(run * series['power_in'][:count], axis=0)
        self.work_loss += np.sum(run * series['power_loss'][:count], axis=0)
        self._capture_boundaries(first_index, series)
        if first_index == 0:
            self.kinetic_start = series['kinetic_energy'][0].copy()
        if include_last:
            self.kinetic_end = series['kinetic_energy'][count - 1].copy()

    def _capture_boundaries(self, first_index: int, series: dict) -> None:
        """Interpolate the COM and heading at the boundaries inside this chunk's samples
        (all of them, the shared last one included, so no boundary falls between chunks)."""
        samples = series['com_x'].shape[0]
        u = self.boundaries / self.dt - first_index                        # (B, K+1), in samples
        inside = (u >= 0) & (u <= samples - 1)
        if not inside.any():
            return
        lower = np.clip(np.floor(np.nan_to_num(u)).astype(int), 0, max(samples - 2, 0))
        upper = np.minimum(lower + 1, samples - 1)
        s = np.nan_to_num(u) - lower
        # Cubic Hermite basis on [0, 1] (value and slope at both ends; slopes times dt).
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        for key, rate_key in _AT_BOUNDARIES.items():
            values = np.asarray(series[key]).reshape(samples, -1).T           # (B, samples)
            rates = np.asarray(series[rate_key]).reshape(samples, -1).T * self.dt
            low, high = (np.take_along_axis(values, i, axis=1) for i in (lower, upper))
            low_rate, high_rate = (np.take_along_axis(rates, i, axis=1) for i in (lower, upper))
            value = h00 * low + h10 * low_rate + h01 * high + h11 * high_rate
            self.at_boundaries[key] = np.where(inside, value, self.at_boundaries[key])

    def _simpson(self, index):
        """Composite Simpson weights over the whole run (3/8 rule on the last three
        intervals when their count is odd): the energy balance needs O(dt^4) quadrature."""
        n = self.n_steps
        if n < 3:
            return self._trapezoid(index, 0, n)
        tail = 3 if n % 2 else 0
        body = n - tail
        weight = np.where(index % 2 == 1, 4.0, 2.0)
        weight = np.where((index == 0) | (index == body), 1.0, weight) / 3.0
        weight = np.where(index > body, 0.0, weight)
        if tail:
            eighths = np.select([index == body, index == n, index > body], [3.0 / 8.0, 3.0 / 8.0, 9.0 / 8.0],
                                0.0)
            weight = weight + eighths
        return self.dt * np.where(index <= n, weight, 0.0)

    def _window_weights(self, index):
        """dt * integral over the window of each sample's linear hat function."""
        def antiderivative(x):    # of the hat max(0, 1 - |x|), x in samples from its centre
            x = np.clip(x, -1.0, 1.0)
            return np.where(x < 0, 0.5 * (x + 1.0) ** 2, 1.0 - 0.5 * (1.0 - x) ** 2)
        return self.dt * (antiderivative(self.end / self.dt - index)
                          - antiderivative(self.start / self.dt - index))

    def _trapezoid(self, index, lo, hi):
        inside = (index >= lo) & (index <= hi)
        edge = (index == lo) | (index == hi)
        return self.dt * (inside - 0.5 * edge)

    def summary(self, model, friction, alpha, periods) -> dict:
        """Averaged figures per rollout (arrays (B,)), SI units; see docs/dynamics.md and
        :mod:`snake_energy.core.figures` for the definitions."""
        span = self.end - self.start
        mean = {key: value / span for key, value in self.sums.items()}
        motion = self._locomotion(span)
        speed = motion['speed']
        power_in = mean['power_in']
        with np.errstate(divide='ignore', invalid='ignore'):
            if friction.is_linear:
                tow = figures.tow_efficiency(power_in, model.total_mass, speed, c_t=friction.c_t)
            else:
                tow = figures.tow_efficiency(power_in, model.total_mass, speed, mu_t=friction.mu_t,
                                             gravity=model.gravity)
            tracking = np.sqrt(mean['tracking_error_sq'])
            residual_j = self.work_in - self.work_loss - (self.kinetic_end - self.kinetic_start)
            scale = np.maximum(np.abs(self.work_in), np.abs(self.work_loss))
            out = {
                'speed': speed,
                'arc_speed': motion['arc_speed'],
                'heading_rate': motion['heading_rate'],
                'turning_radius': motion['turning_radius'],
                'power_in': power_in,
                'power_positive': mean['power_positive'],
                'power_negative': mean['power_negative'],
                'power_loss': mean['power_loss'],
                'kinetic_energy': mean['kinetic_energy'],
                'loss_ratio': figures.loss_ratio(mean['power_loss'], mean['kinetic_energy']),
                'cost_of_transport': figures.cost_of_transport(power_in, model.total_mass, speed,
                                                               model.gravity),
                'tow_efficiency': tow,
                'tracking_error_rms': tracking,
                'tracking_error_percent': 100.0 * tracking / (2.0 * np.asarray(alpha)),
                'energy_balance_residual': np.where(scale > 0, np.abs(residual_j) / scale, 0.0),
                'energy_balance_residual_j': residual_j,
                'work_in': self.work_in,
                'work_loss': self.work_loss,
                'periods_averaged': np.asarray(periods),
                'window_start': self.start,
                'window_end': self.end,
            }
        return {key: np.atleast_1d(value) for key, value in out.items()}

    def _locomotion(self, span) -> dict:
        """figures.locomotion per rollout (their period counts differ), as arrays (B,)."""
        keys = ('speed', 'arc_speed', 'heading_rate', 'turning_radius')
        out = {key: np.full(span.shape, np.nan) for key in keys}
        for b in range(span.shape[0]):
            used = np.isfinite(self.boundaries[b])
            com = np.stack([self.at_boundaries['com_x'][b, used], self.at_boundaries['com_y'][b, used]],
                           axis=-1)
            motion = figures.locomotion(com, self.at_boundaries['heading'][b, used], span[b])
            for key in keys:
                out[key][b] = motion[key]
        return out
