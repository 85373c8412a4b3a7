"""Energy accounting: per-sample power and energy series, and their whole-period averages.

Definitions (the paper's Eq. 14-15 are garbled in print; these are derived):

* ``power_in`` P_in = sum_i tau_i dphi_i/dt (W): mechanical input power of the joints.
  ``power_positive``/``power_negative``: the sums of each joint's positive / negative
  part (W), i.e. the motoring and the braking (regenerative) power.
* ``power_loss`` P_L (W, >= 0): power dissipated by ground friction.
* ``kinetic_energy`` K_E (J): translation plus rotation of every link (plus rotor inertia).
* Energy balance: ``integral(P_in) = integral(P_L) + Delta K_E`` over the run.

Averages are taken over the whole gait periods that follow a transient of
``skip_periods`` periods (at least 2), aligned to the sample grid (time step dt).
"""
from __future__ import annotations

import math

import numpy as np

from . import chain

SERIES_KEYS = ('power_in', 'power_positive', 'power_negative', 'power_loss', 'kinetic_energy',
               'speed_along_heading', 'tracking_error_sq', 'com_x', 'com_y', 'com_vx', 'com_vy',
               'heading', 'heading_rate')
_AVERAGED = ('power_in', 'power_positive', 'power_negative', 'power_loss', 'kinetic_energy',
             'speed_along_heading', 'tracking_error_sq', 'heading_rate')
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
        'speed_along_heading': com_vx * np.cos(heading) + com_vy * np.sin(heading),
        'tracking_error_sq': np.mean((q_ref - np.diff(theta, axis=-1)) ** 2, axis=-1),
        'com_x': rx.mean(axis=-1), 'com_y': ry.mean(axis=-1), 'com_vx': com_vx, 'com_vy': com_vy,
        'heading': heading, 'heading_rate': omega.mean(axis=-1),
    }


def averaging_window(omega, duration: float, dt: float, skip_periods: float = MIN_SKIP_PERIODS):
    """Window (start, end) in s and the whole number of periods averaged, per rollout.

    omega: rad/s, shape (B,). The window starts after ``skip_periods`` periods and
    spans as many whole periods as fit (exact times; the samples are interpolated
    linearly at its ends). With omega = 0 there is no period: the whole run is
    averaged and the period count is 0. Raises ValueError when the run is shorter
    than ``skip_periods + 1`` periods.
    """
    if skip_periods < MIN_SKIP_PERIODS:
        raise ValueError(f'skip_periods must be >= {MIN_SKIP_PERIODS}, got {skip_periods}')
    omega = np.abs(np.asarray(omega, dtype=float))
    n_steps = int(round(duration / dt))
    moving = omega > 0
    period = np.where(moving, 2.0 * math.pi / np.where(moving, omega, 1.0), 0.0)
    periods = np.where(moving, np.floor((duration - skip_periods * period) / np.where(moving, period, 1.0)
                                        + 1e-9), 0)
    if np.any(moving & (periods < 1)):
        worst = float(np.max(np.where(moving, (skip_periods + 1) * period, 0.0)))
        raise ValueError(f'duration {duration:g} s is too short: need at least {worst:.3g} s '
                         f'({skip_periods:g} transient periods plus one averaged period)')
    start = np.where(moving, skip_periods * period, 0.0)
    end = np.where(moving, (skip_periods + periods) * period, n_steps * dt)
    return start, np.minimum(end, n_steps * dt), periods.astype(int)


class WindowAverages:
    """Accumulates integrals of the series, chunk by chunk, for B rollouts.

    start, end: s, each rollout's averaging window (B,); n_steps: index of the
    last sample of the run; dt: s. Window integrals are those of the piecewise-linear
    interpolant of the samples (trapezoidal, exact window ends); whole-run energy
    integrals use Simpson's rule.
    """

    def __init__(self, start, end, n_steps: int, dt: float):
        self.start, self.end, self.n_steps, self.dt = np.asarray(start), np.asarray(end), n_steps, dt
        batch = self.start.shape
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
        if first_index == 0:
            self.kinetic_start = series['kinetic_energy'][0].copy()
        if include_last:
            self.kinetic_end = series['kinetic_energy'][count - 1].copy()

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
        """Averaged figures per rollout (arrays (B,)), SI units; see docs/dynamics.md."""
        span = self.end - self.start
        mean = {key: value / span for key, value in self.sums.items()}
        speed = mean['speed_along_heading']
        heading_rate = mean['heading_rate']     # = heading change over the window / its length
        power_in = mean['power_in']
        weight = model.total_mass * model.gravity
        with np.errstate(divide='ignore', invalid='ignore'):
            if friction.is_linear:
                tow_power = friction.c_t * model.total_mass * speed ** 2
            else:
                tow_power = friction.mu_t * weight * np.abs(speed)
            tracking = np.sqrt(mean['tracking_error_sq'])
            residual_j = self.work_in - self.work_loss - (self.kinetic_end - self.kinetic_start)
            scale = np.maximum(np.abs(self.work_in), np.abs(self.work_loss))
            out = {
                'speed': speed,
                'heading_rate': heading_rate,
                # A straight gait turns by numerical noise only: below 1 mrad over the
                # window the radius is reported as infinite.
                'turning_radius': np.where(np.abs(heading_rate) * span > 1e-3, speed / heading_rate, np.inf),
                'power_in': power_in,
                'power_positive': mean['power_positive'],
                'power_negative': mean['power_negative'],
                'power_loss': mean['power_loss'],
                'kinetic_energy': mean['kinetic_energy'],
                'loss_ratio': mean['power_loss'] / mean['kinetic_energy'],
                'cost_of_transport': power_in / (weight * speed),
                'tow_efficiency': tow_power / power_in,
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
        return out
