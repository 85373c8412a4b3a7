"""The one definition of every energy and locomotion figure of the snake.

ROS-free (NumPy and the description only). The dynamics core's rollouts, the
``simulate`` CLI, the energy study and its optimiser, the sim node's
diagnostics, the live ``energy_monitor`` and the bag ``report`` all compute
their figures with these functions, so a figure means the same everywhere and
simulation and robot agree by construction.

Conventions: SI units; REP-103 (x forward, y left, yaw CCW positive); links and
joints are numbered from the tail (array index 0 = link 1 / joint 1). Figures
accept NumPy arrays and broadcast (a batch of rollouts is an array of figures).

Averaging (:func:`averaging_window`): skip a start-up transient of whole gait
periods, then average over the largest whole number of periods that fits. The
mean of a sampled signal over the window is the integral of its piecewise-linear
interpolant divided by the window's length.

Locomotion (:func:`locomotion`), from the COM and the body heading at the
period boundaries of the window (they are periodic in steady state, so nothing
of the lateral sway is left):

* ``speed`` (m/s): net COM displacement over the window's whole periods divided
  by their duration, signed: + when the snake moves toward its head. This is
  how fast the snake gets somewhere.
* ``arc_speed`` (m/s): the sum of the per-period chords (each signed the same
  way) divided by the duration: the speed along a curved path. Equal to
  ``speed`` for a straight gait; larger on a circle.
* ``heading_rate`` (rad/s): body rotation over the whole periods / duration
  (CCW positive); ``turning_radius`` (m) = arc_speed / heading_rate (infinite
  when the body turns by less than 1 mrad over the window).

The body heading is the mean of the link headings; the COM is the mean of the
link centres of mass (equal links). On the robot both come from a base pose
(URDF ``base_link`` = link 1's tail tip with link 1's yaw, e.g. from motion
capture or /odom) and the joint angles: :func:`body_com_and_heading`.
"""
from __future__ import annotations

import math

import numpy as np

# The body must turn by more than this over the window for a finite turning radius.
TURN_THRESHOLD_RAD = 1e-3


# -- averaging window -----------------------------------------------------------------------
def averaging_window(t_first, t_last, period_s=None, skip_periods: int = 2):
    """(start s, end s, whole periods) of the averaging window; broadcasts over arrays.

    With a gait period P (s; None, NaN, 0 or inf: none): start after ``skip_periods``
    periods from ``t_first``, end after the largest whole number of periods that fits
    before ``t_last``. If none fits, the window is what is left after the skip (or the
    whole record if nothing is left) and the period count is 0, which marks the
    figures as not a whole-period average. Without a period: the whole record, 0.
    """
    if isinstance(skip_periods, bool) or int(skip_periods) != skip_periods or skip_periods < 0:
        raise ValueError(f'skip_periods must be an integer >= 0, got {skip_periods!r}')
    t_first, t_last = np.asarray(t_first, dtype=float), np.asarray(t_last, dtype=float)
    if np.any(~(t_last >= t_first)):
        raise ValueError(f'window end {t_last} before its start {t_first}')
    period = np.asarray(np.nan if period_s is None else period_s, dtype=float)
    if np.any(period < 0):
        raise ValueError(f'period_s must be >= 0, got {period_s}')
    has_period = np.isfinite(period) & (period > 0)
    safe_period = np.where(has_period, period, 1.0)
    start = t_first + skip_periods * safe_period
    # The small slack keeps a record of exactly k periods from rounding to k - 1.
    whole = np.floor((t_last - start) / safe_period + 1e-9)
    periods = np.where(has_period & (start < t_last) & (whole >= 1), whole, 0).astype(int)
    start = np.where(has_period & (start < t_last), start, t_first)
    end = np.where(periods > 0, np.minimum(start + periods * safe_period, t_last), t_last)
    if start.ndim == 0:
        return float(start), float(end), int(periods)
    return start, end, periods


def window_boundaries(start, period_s, periods: int, end=None) -> np.ndarray:
    """s, the period boundaries start, start + P, .., start + periods P (periods + 1 values);
    ``[start, end]`` when ``periods`` is 0 (not a whole-period window)."""
    if periods == 0:
        return np.array([float(start), float(end)])
    return float(start) + float(period_s) * np.arange(periods + 1)


def window_mean(t, y, start: float, end: float):
    """Mean over [start, end] of the piecewise-linear interpolant of samples y(t).

    t: s (T,), increasing; y: (T,) or (T, k). Returns a float or a (k,) array.
    """
    return window_integral(t, y, start, end) / (end - start)


def window_integral(t, y, start: float, end: float):
    """Integral over [start, end] of the piecewise-linear interpolant of y(t) (trapezoid
    rule with the window ends interpolated). t (T,) s increasing; y (T,) or (T, k)."""
    grid, values = window_samples(t, y, start, end)
    widths = np.diff(grid)
    mid = 0.5 * (values[1:] + values[:-1])
    return _scalar(np.tensordot(widths, mid, axes=(0, 0)))


def interval_integral(t, y, start: float, end: float):
    """Integral over [start, end] of samples that each hold the mean over the interval
    ending at their time, (t[k-1], t[k]]: a joint-state record (the modules' FEEDBACK
    reports velocity and torque so, the DBC says; the simulator's instantaneous samples
    at a uniform rate make it the rectangle rule, which over whole periods of a periodic
    signal agrees with the trapezoid). The first sample's interval is empty.

    Why not the trapezoid: a short interval after a late one (a loop catching up) holds
    the transient of the setpoint that just landed; the trapezoid would weight it by
    half its neighbour's interval too. t (T,) s increasing; y (T,) or (T, k).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    widths = np.clip(t[1:], start, end) - np.clip(t[:-1], start, end)
    return _scalar(np.tensordot(widths, y[1:], axes=(0, 0)))


def interval_mean(t, y, start: float, end: float):
    """Mean over [start, end] of interval-mean samples (:func:`interval_integral`)."""
    return interval_integral(t, y, start, end) / (end - start)


def interval_work(t, joint_positions, joint_efforts, start: float, end: float):
    """J, the joints' input work over [start, end] from a joint-state record whose efforts
    are means over the interval each sample ends, (t[k-1], t[k]] (the modules' FEEDBACK,
    the simulator's /joint_states): sum_k tau[k] * (q[k] - q[k-1]), an interval cut by
    the window counted by the part inside it.

    Returns (per joint (n,), per interval summed over the joints (T-1,)).

    Why displacement, not tau*dq*dt: a module's interval is its own (a SYNC handled
    late, whole physics steps), not the stamps' one, and a mean torque weighted by the
    wrong interval is biased where the interval and the torque go together (a short
    interval after a late one holds the transient of the setpoint that just landed).
    The positions at the interval's ends cover the module's own interval, whatever its
    length, and a sample repeated in the record adds nothing. t (T,) s increasing;
    joint_positions rad, joint_efforts N*m, (T, n).
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(joint_positions, dtype=float)
    tau = np.asarray(joint_efforts, dtype=float)
    full = np.diff(t)
    inside = np.clip(t[1:], start, end) - np.clip(t[:-1], start, end)
    share = np.divide(inside, full, out=np.zeros_like(full), where=full > 0)
    work = tau[1:] * np.diff(q, axis=0) * share[:, None]
    return work.sum(axis=0), work.sum(axis=1)


def window_samples(t, y, start: float, end: float):
    """(grid, values): the samples strictly inside (start, end) plus the interpolated ends."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    inside = (t > start) & (t < end)
    grid = np.concatenate(([start], t[inside], [end]))
    columns = y.reshape(len(t), -1)
    values = np.column_stack([np.interp(grid, t, column) for column in columns.T])
    return grid, values.reshape((len(grid),) + y.shape[1:])


# -- energy ---------------------------------------------------------------------------------
def joint_power(joint_efforts, joint_velocities):
    """W per joint, tau_i * dphi_i/dt (N*m times rad/s); sum over the last axis for P_in."""
    return np.asarray(joint_efforts, dtype=float) * np.asarray(joint_velocities, dtype=float)


def loss_ratio(power_loss, kinetic_energy):
    """1/s, P_L / K_E (the paper's Table 2 "%P_L" once its units are restored)."""
    with np.errstate(divide='ignore', invalid='ignore'):
        return _scalar(np.where(np.asarray(kinetic_energy) > 0,
                                np.asarray(power_loss) / np.asarray(kinetic_energy), np.nan))


def cost_of_transport(power_in, total_mass, speed, gravity):
    """1 (dimensionless), P_in / (M g |V|): input energy per weight and distance.

    power_in W, total_mass kg, speed m/s (net, any sign), gravity m/s^2. NaN when the
    snake does not move or an input is not finite.
    """
    denominator = np.asarray(total_mass, dtype=float) * gravity * np.abs(np.asarray(speed, dtype=float))
    with np.errstate(divide='ignore', invalid='ignore'):
        return _scalar(np.where(denominator > 0, np.asarray(power_in, dtype=float) / denominator,
                                np.nan))


def power_at_speed(power_in, speed, target_speed):
    """W the same shape needs at ``target_speed``: P_in (V / V_measured)^2, from rate
    independence (speed close to proportional to omega at a fixed shape, power to its
    square); inf if it does not move forward."""
    if not speed > 0:
        return math.inf
    return power_in * (target_speed / speed) ** 2


def tow_power(total_mass, speed, *, c_t=None, mu_t=None, gravity=None):
    """W, the power to tow the straight body at ``speed`` (m/s) along its axis.

    Viscous (c_t, 1/s per unit mass): C_T M V^2. Coulomb (mu_t, with gravity m/s^2):
    mu_T M g |V|. Give exactly one of c_t and mu_t.
    """
    if (c_t is None) == (mu_t is None):
        raise ValueError('give exactly one of c_t (viscous) and mu_t (Coulomb)')
    mass, speed = np.asarray(total_mass, dtype=float), np.asarray(speed, dtype=float)
    if c_t is not None:
        return _scalar(c_t * mass * speed ** 2)
    if gravity is None:
        raise ValueError('Coulomb tow power needs gravity')
    return _scalar(mu_t * mass * gravity * np.abs(speed))


def tow_efficiency(power_in, total_mass, speed, *, c_t=None, mu_t=None, gravity=None):
    """1, tow power / P_in (Saito, Fukaya and Iwasaki 2002): at most 1 for this friction
    model. NaN when P_in <= 0 or an input is not finite. Units as :func:`tow_power`."""
    towing = np.asarray(tow_power(total_mass, speed, c_t=c_t, mu_t=mu_t, gravity=gravity))
    power_in = np.asarray(power_in, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        return _scalar(np.where(power_in > 0, towing / power_in, np.nan))


# -- locomotion -----------------------------------------------------------------------------
def locomotion(com_xy, heading, duration):
    """Locomotion figures from the COM and body heading at the window's period boundaries.

    com_xy: m, (..., K+1, 2) at the K+1 boundaries of K whole periods (or the two ends
    of a window that is not whole periods); heading: rad, (..., K+1), unwrapped body
    heading there; duration: s, the window's length (...). Returns a dict of arrays (...):
    ``speed``, ``arc_speed`` (m/s), ``heading_rate`` (rad/s), ``turning_radius`` (m),
    ``displacement`` (m, (..., 2), net COM displacement). See the module doc.
    """
    com_xy = np.asarray(com_xy, dtype=float)
    heading = np.asarray(heading, dtype=float)
    duration = np.asarray(duration, dtype=float)
    chords = np.diff(com_xy, axis=-2)                                      # (..., K, 2)
    # Each chord is signed by the body's direction over its period (the mean of the
    # headings at its ends); the net displacement by the mean over the window.
    mid = 0.5 * (heading[..., 1:] + heading[..., :-1])
    along = chords[..., 0] * np.cos(mid) + chords[..., 1] * np.sin(mid)
    arc = np.sum(np.copysign(np.hypot(chords[..., 0], chords[..., 1]), along), axis=-1)
    displacement = com_xy[..., -1, :] - com_xy[..., 0, :]
    mean_heading = heading.mean(axis=-1)
    net_along = displacement[..., 0] * np.cos(mean_heading) + displacement[..., 1] * np.sin(mean_heading)
    net = np.copysign(np.hypot(displacement[..., 0], displacement[..., 1]), net_along)
    turned = heading[..., -1] - heading[..., 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        speed = net / duration
        arc_speed = arc / duration
        heading_rate = turned / duration
        radius = np.where(np.abs(turned) > TURN_THRESHOLD_RAD, arc_speed / heading_rate, np.inf)
    return {'speed': _scalar(speed), 'arc_speed': _scalar(arc_speed),
            'heading_rate': _scalar(heading_rate), 'turning_radius': _scalar(radius),
            'displacement': displacement}


def locomotion_from_samples(t, com_xy, heading, boundaries):
    """:func:`locomotion` from sampled COM m (T, 2) and unwrapped heading rad (T,) at
    times t s (T,), interpolated linearly at the window ``boundaries`` (s, increasing)."""
    t = np.asarray(t, dtype=float)
    com_xy = np.asarray(com_xy, dtype=float)
    heading = np.unwrap(np.asarray(heading, dtype=float))
    points = np.column_stack([np.interp(boundaries, t, com_xy[:, k]) for k in range(2)])
    return locomotion(points, np.interp(boundaries, t, heading), boundaries[-1] - boundaries[0])


# -- kinematics of the description's chain --------------------------------------------------
def link_headings(base_yaw, joint_positions):
    """rad, (..., n) headings of the n links: link 1's yaw plus the joint angles summed
    from the tail. base_yaw (...) rad; joint_positions (..., n-1) rad, joint 1 first."""
    base_yaw = np.asarray(base_yaw, dtype=float)
    q = np.asarray(joint_positions, dtype=float)
    zero = np.zeros(q.shape[:-1] + (1,))
    return base_yaw[..., None] + np.concatenate([zero, np.cumsum(q, axis=-1)], axis=-1)


def body_com_and_heading(base_pose, joint_positions, link_length: float):
    """(COM m (..., 2), body heading rad (...)) of a chain of equal uniform links.

    base_pose: (..., 3) [x m, y m, yaw rad] of the URDF ``base_link`` (link 1's tail tip,
    link 1's heading); joint_positions: (..., n-1) rad; link_length: m, joint to joint.
    The body heading is the mean link heading; the COM the mean of the link CMs (at
    half a link from each link's tail-side joint).
    """
    base_pose = np.asarray(base_pose, dtype=float)
    theta = link_headings(base_pose[..., 2], joint_positions)
    step_x, step_y = link_length * np.cos(theta), link_length * np.sin(theta)
    # Link k's CM: the tail tip, plus the whole links before it, plus half of link k.
    cm_x = np.cumsum(step_x, axis=-1) - 0.5 * step_x
    cm_y = np.cumsum(step_y, axis=-1) - 0.5 * step_y
    com = np.stack([base_pose[..., 0] + cm_x.mean(axis=-1), base_pose[..., 1] + cm_y.mean(axis=-1)],
                   axis=-1)
    return com, theta.mean(axis=-1)


def _scalar(value):
    """A 0-d array as a float; arrays as they are."""
    value = np.asarray(value)
    return float(value) if value.ndim == 0 else value


__all__ = ['TURN_THRESHOLD_RAD', 'averaging_window', 'window_boundaries', 'window_mean',
           'window_integral', 'window_samples', 'joint_power', 'loss_ratio', 'cost_of_transport',
           'tow_power', 'tow_efficiency', 'locomotion', 'locomotion_from_samples', 'link_headings',
           'body_com_and_heading']
