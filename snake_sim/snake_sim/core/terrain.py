"""What ground the joints feel: viscous friction estimated from proprioception (ROS-free).

From a window of joint positions q (rad), velocities dq (rad/s) and efforts tau (N*m)
sampled at times t (s), as ``/joint_states`` carries them on the sim and on the
robot, :func:`estimate_viscous_friction` finds the coefficients C_T, C_N (1/s, per
unit mass, the description's ``surfaces``) whose model torques best match the
measured ones.

Method. The base is unactuated, so for a candidate ground the base moves as the model
predicts for the measured joint motion: the dynamics core's kinematic mode (RK4 on
the base momentum, :mod:`.kinematic`) driven by the measured joints (a cubic Hermite
spline through q and dq, so the velocities are the measured ones), from rest at the
window's start; the joint torques are the inverse dynamics of the whole motion
(:func:`.kinematic.reconstruct`). The fit is scipy's ``least_squares`` on log C_T and
log C_N (both stay positive; relative steps), over the samples after ``burn_in_s``
(the base's unknown initial velocity dies out in about 1/C_N), matching the torques
averaged over runs of samples of at least FIT_INTERVAL_S (0.1 s), each weighted by
its length. The samples' instants come from their stamps and, for each interval, from
the displacement its mean velocity made (:func:`sample_instants`). The covariance comes
from the Jacobian at the optimum, scaled by the residual variance; R^2 is the share
of the measured (0.1 s mean) torque variance the model explains.

Identifiability. Viscous friction is linear in the velocities: at fixed C_T/C_N the
torques scale with C_N (apart from the small inertial part), and the base motion,
so the torques' shape, depends on the ratio. A travelling wave gives both. A body at
rest gives nothing (zero torque at any ground): refused. A body whose shape does not
change (a rigid turn) cannot separate C_T from C_N either.

Odometry without motion capture: :func:`model_odometry` integrates the base motion
the model predicts (on the estimated ground) to a pose, and :class:`OdometryChain`
joins the windows into one odometry (the terrain_estimator node publishes it on
``/odom/model``).

Coulomb friction: :func:`estimate_coulomb_friction` fits mu_T, mu_N the same way with
the model's regularised Coulomb friction. The torques then scale with mu_N at a fixed
mu_T/mu_N (the normal load is the weight), and the ratio shapes the base motion.
"""
from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from scipy import integrate, interpolate, optimize

from . import kinematic
from .friction import FrictionModel

MODEL_STEP_S = 2e-3          # s, the base integration step (RK4; half-step shape grid)
MIN_SAMPLES = 20             # samples the fit needs after the burn-in
C_BOUNDS = (1e-3, 1e4)       # the search range of the coefficients (1/s viscous, mu Coulomb)


@dataclasses.dataclass(frozen=True)
class FrictionEstimate:
    """c_t, c_n: the tangential and normal coefficients of ``kind``: C_T, C_N in 1/s
    (viscous) or mu_T, mu_N (Coulomb, dimensionless); their 1-sigma relative
    uncertainties (from the fit's covariance); ratio tangential/normal; r_squared:
    share of the torque variance explained; rms_residual N*m; samples: torque samples
    fitted (per joint); success and message as scipy's."""
    c_t: float
    c_n: float
    c_t_relative_std: float
    c_n_relative_std: float
    r_squared: float
    rms_residual: float
    samples: int
    evaluations: int
    success: bool
    message: str
    kind: str = 'viscous'

    @property
    def ratio(self) -> float:
        return self.c_t / self.c_n


# A stamp interval this many times the window's median is a gap (joint states lost for
# a while, not one late control cycle): the interval-mean velocities do not span it, so
# its length is the stamps' and the integration of the velocities starts again after
# it. It was 1.5: through the CAN bridge every late control cycle (7-12 ms at 200 Hz)
# then started a stretch of its own, placed by a few quantized positions, and the
# steps between stretches buried the torques.
GAP_FACTOR = 10.0
# How well a displacement tells the length of a sample's interval (rad: two positions
# quantized to 1e-4 rad on the bus), and the least the stamp intervals are trusted to
# (s); how well they are is measured on each window: see sample_instants.
DISPLACEMENT_SIGMA_RAD = 1e-4
MIN_STAMP_SIGMA_S = 1e-7
# The fit compares the measured and the model's torques averaged over runs of samples
# at least this long (s), each counted by its length (WEIGHT_BY_INTERVAL): within a
# control cycle the servo torque swings with what 200 Hz samples do not resolve (its
# response to each new setpoint, to a late SYNC's aged reference), and over a tenth of
# a second that averages out while the gait's torque (periods of seconds) does not.
# Through the bridge, sample by sample, the few means after a late cycle carried most
# of the misfit (probe_hil_power --estimate prints the fit without them).
FIT_INTERVAL_S = 0.1
# Where the samples are this many times further apart than the window's median, they
# do not resolve the motion (a starved host: through bridge_loopback with two busy
# processes beside it the control loop fell to tens of Hz for seconds, each setpoint a
# jerk, and such windows were 20 % off): the fit leaves out
# the intervals that hold such a stretch and those starting within
# UNRESOLVED_SETTLE_S (s) after it, while the model's base settles back.
UNRESOLVED_FACTOR = 3.0
UNRESOLVED_SETTLE_S = 0.3
WEIGHT_BY_INTERVAL = True


def _gaps(steps: np.ndarray) -> np.ndarray:
    """Indices of the samples that follow a gap (see GAP_FACTOR)."""
    if not len(steps):
        return np.zeros(0, dtype=int)
    return np.flatnonzero(steps > GAP_FACTOR * np.median(steps)) + 1


def sample_instants(t, q, dq) -> np.ndarray:
    """s (T,): when the samples were taken, from the stamps ``t`` and from the samples
    themselves. Each sample's velocity is the mean over its interval, so the
    displacement to it is that mean times the interval's length: over all joints, the
    least-squares length, weighted against the stamp interval (displacements known to
    DISPLACEMENT_SIGMA_RAD; stamp intervals to what they differ from the data's by in
    this window, robustly: float joint states keep their stamps, a body at rest too).
    Their sum is tied to the stamps by a robust line (offset and rate from the medians
    of two halves): the stamps keep the long run, the data the intervals.

    Why: the bridge stamped joint states with its control cycle's start until stop 17,
    and the SYNC (the instant the modules sample) goes out later, after the cycle's
    other work; the intervals the means cover then differed from the stamps' by
    0.27-3.78 ms RMS, from these by 10-34 us. The bridge now stamps the SYNC's send
    (0.008-0.015 ms RMS); bags recorded before, and other sources, still need this
    (``benchmarks/probe_hil_power.py --estimate`` prints both)."""
    t, q, dq = (np.asarray(a, dtype=float) for a in (t, q, dq))
    steps = np.diff(t)
    if not len(steps):
        return t.copy()
    moved, speed = np.diff(q, axis=0), dq[1:]
    along, squared = np.sum(speed * moved, axis=1), np.sum(speed * speed, axis=1)
    # How far the stamp intervals are from what the data say (robust: a normal's sigma
    # from the median deviation where the joints move), at least MIN_STAMP_SIGMA_S.
    moving = squared > 1e-6
    stamp_sigma = MIN_STAMP_SIGMA_S
    if moving.any():
        deviation = np.abs(steps[moving] - along[moving] / squared[moving])
        stamp_sigma = max(1.4826 * float(np.median(deviation)), MIN_STAMP_SIGMA_S)
    weight_q, weight_t = DISPLACEMENT_SIGMA_RAD ** -2, stamp_sigma ** -2
    lengths = (weight_q * along + weight_t * steps) / (weight_q * squared + weight_t)
    median = np.median(steps)
    lengths = np.clip(lengths, 0.02 * median, GAP_FACTOR * median)
    gaps = _gaps(steps) - 1
    lengths[gaps] = steps[gaps]
    summed = np.concatenate([[0.0], np.cumsum(lengths)])
    # t ~ t_0 + summed (1 + rate) + offset, robustly: stamps have outliers of tens of ms
    off = t - t[0] - summed
    half = len(t) // 2
    rate = 0.0
    if half >= 2 and summed[-1] > summed[half - 1]:
        rate = float((np.median(off[half:]) - np.median(off[:half]))
                     / (np.median(summed[half:]) - np.median(summed[:half])))
    instants = t[0] + summed * (1.0 + rate)
    return instants + np.median(t - instants)


def positions_from_interval_means(t, q, dq) -> np.ndarray:
    """rad (T, n): the joint positions at the instants ``t`` as the integral of the
    interval-mean velocities (each sample's dq is the mean over the interval since the
    one before, so dq_k (t_k - t_(k-1)) is that interval's displacement), placed by the
    measured positions (the mean offset per stretch between gaps).

    Why: positions cross the bus quantized (FEEDBACK POSITION: 1e-4 rad), and twice
    differentiated at 200 Hz that is ~3 rad/s^2 of noise in the accelerations, which
    buried the torques the fit matches (R^2 -0.7 on the emulator's FEEDBACK in lock
    step); the velocities' 1e-3 rad/s steps integrate to far less. On the simulator's
    float joint states the two agree to rounding."""
    t, q, dq = (np.asarray(a, dtype=float) for a in (t, q, dq))
    steps = np.diff(t)
    out = np.empty_like(q)
    for part in np.split(np.arange(len(t)), _gaps(steps)):
        travelled = np.vstack([np.zeros(q.shape[1]),
                               np.cumsum(dq[part[1:]] * steps[part[1:] - 1][:, None], axis=0)])
        out[part] = travelled + (q[part] - travelled).mean(axis=0)
    return out


class JointMotion:
    """The measured joint motion on the model's half-step grid: psi, dpsi, ddpsi (link
    headings relative to link 1, and their rates) from a cubic spline through the
    positions, made from the interval-mean velocities (:func:`positions_from_interval_means`).

    Not a Hermite spline with the velocities for slopes: /joint_states' velocities are
    means over the interval before each stamp (:mod:`snake_description.interval_means`),
    and taken as the slopes at the stamps they gave accelerations wrong by ~3x at 100 Hz
    (the fit's R^2 went to -108 on the simulator's own joint states)."""

    def __init__(self, t, q, dq, step_s: float = MODEL_STEP_S):
        self.step_s = step_s
        self.steps = int(math.floor((t[-1] - t[0]) / step_s + 1e-9))
        self.grid = t[0] + 0.5 * step_s * np.arange(2 * self.steps + 1)
        spline = interpolate.CubicSpline(t, positions_from_interval_means(t, q, dq), axis=0)
        self.psi, self.dpsi, self.ddpsi = (kinematic.relative_headings(spline(self.grid, k))
                                           for k in range(3))
        self.joint_acceleration = spline(self.grid[::2], 2)


def _predicted_base(model, friction: FrictionModel, motion: JointMotion):
    """(shape terms on the half-step grid, base momenta (K+1, 3), poses (K+1, 3) = (theta_1
    rad, x m, y m) of link 1 and the tail tip): the base the model predicts for the
    measured joint motion, from rest, starting at the origin with theta_1 = 0."""
    terms = kinematic.shape_terms(model, friction, motion.psi, motion.dpsi)
    h0 = kinematic.initial_momentum(terms[0])
    rate = kinematic.rate_function(model, friction, terms, scalar=True)
    momenta, stages = kinematic.rk4_momentum(rate, [float(v) for v in h0], motion.steps,
                                             motion.step_s)
    return terms, momenta, kinematic.rk4_pose(stages, np.zeros(3), motion.step_s)


def predicted_joint_torques(model, friction: FrictionModel, motion: JointMotion,
                            rotor_inertia: float = 0.0) -> np.ndarray:
    """N*m (K+1, n_joints) at the motion's whole steps: inverse dynamics of the measured
    joint motion with the base the model predicts for ``friction``, from rest."""
    terms, momenta, pose = _predicted_base(model, friction, motion)
    steps = slice(0, None, 2)
    _, _, tau = kinematic.reconstruct(model, friction, momenta, pose, terms[steps],
                                      motion.psi[steps], motion.dpsi[steps],
                                      motion.ddpsi[steps])
    return tau + rotor_inertia * motion.joint_acceleration


@dataclasses.dataclass(frozen=True)
class ModelOdometry:
    """Where the model says the body went: t s (K+1,); theta rad, link 1's heading; x, y m,
    the tail tip (link 1's joint end); in a frame fixed where the window started (link 1
    along +x at the tail tip, REP-105's odom: it starts at the robot, then drifts)."""
    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    y: np.ndarray


def model_odometry(model, friction: FrictionModel, t, q, dq,
                   step_s: float = MODEL_STEP_S) -> ModelOdometry:
    """The base motion ``model`` on ``friction`` predicts for the measured joints (t s,
    q rad, dq rad/s as for :func:`estimate_viscous_friction`), integrated to a pose. The
    base starts from rest: its first ~1/C_N s carry that transient (start the figures
    after it)."""
    t, q, dq, _ = check_window(t, q, dq, np.zeros_like(np.asarray(q, dtype=float)))
    motion = JointMotion(sample_instants(t, q, dq), q, dq, step_s)
    _, _, pose = _predicted_base(model, friction, motion)
    return ModelOdometry(motion.grid[::2], pose[:, 0], pose[:, 1], pose[:, 2])


class OdometryChain:
    """One continuous odometry from the model odometry of overlapping windows.

    Each window's :func:`model_odometry` starts in a frame of its own, from a base at
    rest; :meth:`extend` places a new window's track so that it agrees with the pose
    already published at the last published instant (a rigid motion in the plane) and
    returns the samples after that instant, every ``sample_s`` seconds: REP-105's
    odom, continuous, drifting as odometry does (a window that does not overlap the
    last one, or stamps that went back, start it again: ``restarts``). The first window's samples start
    ``burn_in_s`` after its start (the base's start from rest has died out by then),
    the later ones long after it when windows overlap by more than the burn-in.
    """

    def __init__(self, sample_s: float = 0.05, burn_in_s: float = 1.0):
        if not (sample_s > 0 and burn_in_s >= 0):
            raise ValueError(f'sample_s must be > 0 and burn_in_s >= 0, got {sample_s}, '
                             f'{burn_in_s}')
        self.sample_s, self.burn_in_s = float(sample_s), float(burn_in_s)
        self.last: tuple[float, float, float, float] | None = None   # t s, x m, y m, yaw rad
        self.restarts = 0

    def extend(self, track: ModelOdometry) -> np.ndarray:
        """(K, 7) new samples [t s, x m, y m, yaw rad, vx m/s, vy m/s, yaw rate rad/s] of
        base_link in odom (velocities expressed in odom, as
        ``snake_description.conversions.planar_odometry`` takes them); none when the
        track does not contain the last published instant."""
        t, yaw = np.asarray(track.t), np.unwrap(np.asarray(track.theta))
        x, y = np.asarray(track.x), np.asarray(track.y)
        if self.last is not None and not t[0] <= self.last[0] < t[-1]:
            # Stamps went back (a sim reset, a bag looped) or skipped past the last
            # window (joint states stalled): the odometry starts again where it is.
            self.restarts += 1
            self.last = None
        if self.last is None:
            first = t[0] + self.burn_in_s
        else:
            first = self.last[0]
            # the rigid motion taking the track's pose at that instant to the published one
            at = [np.interp(first, t, v) for v in (x, y, yaw)]
            turn = self.last[3] - at[2]
            c, s = math.cos(turn), math.sin(turn)
            x, y = (self.last[1] + c * (x - at[0]) - s * (y - at[1]),
                    self.last[2] + s * (x - at[0]) + c * (y - at[1]))
            yaw = yaw + turn
        times = np.arange(first + (self.sample_s if self.last else 0.0), t[-1] + 1e-12,
                          self.sample_s)
        if len(times) == 0:
            return np.empty((0, 7))
        samples = np.column_stack(
            [times, *(np.interp(times, t, v) for v in (x, y, yaw)),
             *(np.interp(times, t, np.gradient(v, t)) for v in (x, y, yaw))])
        self.last = tuple(float(v) for v in samples[-1, :4])
        return samples


def check_window(t, q, dq, tau) -> tuple[np.ndarray, ...]:
    """The window as float arrays, or ValueError saying what is wrong with it."""
    t = np.asarray(t, dtype=float)
    q, dq, tau = (np.asarray(x, dtype=float) for x in (q, dq, tau))
    if t.ndim != 1 or len(t) < 4:
        raise ValueError(f'need at least 4 samples in time, got {t.shape}')
    for name, x in (('positions', q), ('velocities', dq), ('efforts', tau)):
        if x.shape != (len(t), q.shape[1] if q.ndim == 2 else -1):
            raise ValueError(f'{name}: shape {x.shape}, expected ({len(t)}, joints)')
        if not np.all(np.isfinite(x)):
            raise ValueError(f'{name}: {int(np.sum(~np.isfinite(x)))} values not finite')
    if not np.all(np.diff(t) > 0):
        raise ValueError('times must increase')
    if np.ptp(q, axis=0).max() < 1e-3:
        raise ValueError('the joints do not move: a body at rest tells nothing of its ground')
    return t, q, dq, tau


def estimate_viscous_friction(model, t, q, dq, tau, *, initial=(1.0, 10.0),
                              burn_in_s: float = 1.0, rotor_inertia: float = 0.0,
                              step_s: float = MODEL_STEP_S) -> FrictionEstimate:
    """Viscous C_T, C_N (1/s) of the ground under ``model`` (a SnakeModel) from one window.

    t: s (T,); q rad, dq rad/s, tau N*m: (T, n_joints), the model's joint order and
    sign; initial: (C_T, C_N) the search starts from; burn_in_s: s of the window left
    out of the fit while the predicted base settles. Raises ValueError for a window
    that cannot be fitted (see :func:`check_window`).
    """
    return _estimate_friction(model, t, q, dq, tau, 'viscous', initial, burn_in_s,
                              rotor_inertia, step_s)


def estimate_coulomb_friction(model, t, q, dq, tau, *, initial=(0.1, 1.0),
                              burn_in_s: float = 1.0, rotor_inertia: float = 0.0,
                              step_s: float = MODEL_STEP_S) -> FrictionEstimate:
    """Coulomb mu_T, mu_N (dimensionless) of the ground under ``model`` from one window, as
    :func:`estimate_viscous_friction` (the estimate's ``c_t``, ``c_n`` hold them; its
    ``kind`` says 'coulomb'); initial: (mu_T, mu_N) the search starts from. The model's
    Coulomb friction (``FrictionModel`` kind 'coulomb', regularised at its v_reg) is
    what is fitted; ~10x the viscous fit's cost."""
    return _estimate_friction(model, t, q, dq, tau, 'coulomb', initial, burn_in_s,
                              rotor_inertia, step_s)


def estimated_ground(estimate: FrictionEstimate) -> FrictionModel:
    """The model's friction for an estimate (of either kind)."""
    return _ground(estimate.kind, estimate.c_t, estimate.c_n)


def _ground(kind: str, tangential: float, normal: float) -> FrictionModel:
    if kind == 'coulomb':
        return FrictionModel(c_t=0.0, c_n=0.0, mu_t=tangential, mu_n=normal, kind='coulomb')
    return FrictionModel(c_t=tangential, c_n=normal)


def _fit_intervals(t: np.ndarray, fitted: np.ndarray, length_s: float) -> np.ndarray:
    """Indices into ``t`` of the bounds of the intervals the fit compares: runs of the
    consecutive samples ``fitted`` (each covering the interval since the one before),
    each run at least ``length_s`` long (0: every sample its own), the rest dropped."""
    bounds = [int(fitted[0]) - 1]
    for k in fitted:
        if t[k] - t[bounds[-1]] >= length_s - 1e-12:
            bounds.append(int(k))
    return np.asarray(bounds)


def _resolved(t: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Which fit intervals (between ``bounds``, indices into ``t``) the fit keeps: none
    that holds a sample interval of more than UNRESOLVED_FACTOR times the median, nor
    one that starts within UNRESOLVED_SETTLE_S after such an interval."""
    steps = np.diff(t)
    wide = steps > UNRESOLVED_FACTOR * np.median(steps)
    crossed = np.concatenate([[0], np.cumsum(wide)])
    keep = crossed[bounds[1:]] == crossed[bounds[:-1]]
    ends = t[1:][wide]
    if len(ends):
        starts = t[bounds[:-1]]
        last = np.searchsorted(ends, starts, side='right') - 1
        since = np.where(last >= 0, starts - ends[np.maximum(last, 0)], np.inf)
        keep &= since >= UNRESOLVED_SETTLE_S
    return keep


def _estimate_friction(model, t, q, dq, tau, kind, initial, burn_in_s, rotor_inertia,
                       step_s) -> FrictionEstimate:
    """The least-squares fit of the (tangential, normal) coefficients of ``kind``."""
    t, q, dq, tau = check_window(t, q, dq, tau)
    if q.shape[1] != model.n_joints:
        raise ValueError(f'{q.shape[1]} joints, the model has {model.n_joints}')
    t = sample_instants(t, q, dq)
    motion = JointMotion(t, q, dq, step_s)
    step_times = motion.grid[::2]
    fitted = t >= t[0] + burn_in_s
    fitted &= t <= step_times[-1]
    fitted[0] = False                 # a sample's effort is the mean since the one before
    if fitted.sum() < MIN_SAMPLES:
        raise ValueError(f'{int(fitted.sum())} samples after the {burn_in_s:g} s burn-in, '
                         f'need {MIN_SAMPLES}: a longer window')
    bounds = _fit_intervals(t, np.flatnonzero(fitted), FIT_INTERVAL_S)
    resolved = _resolved(t, bounds)
    if resolved.sum() < MIN_SAMPLES:
        raise ValueError(f'{int(resolved.sum())} fit intervals of {FIT_INTERVAL_S:g} s after '
                         f'the {burn_in_s:g} s burn-in where the samples resolve the motion, '
                         f'need {MIN_SAMPLES}: a longer window')
    # The measured efforts' mean over each fit interval (each sample's effort is the
    # mean over its own interval, so weighted by its length).
    impulse = np.vstack([np.zeros(tau.shape[1]),
                         np.cumsum(tau[1:] * np.diff(t)[:, None], axis=0)])
    lengths = np.diff(t[bounds])
    measured = (np.diff(impulse[bounds], axis=0) / lengths[:, None])[resolved]
    lengths = lengths[resolved]
    # Each interval's residual counts by its length (relative to the median): the torque
    # swings with what the samples do not resolve (the servo's response to each new
    # setpoint), and a mean over a short interval carries more of that swing.
    weights = np.sqrt(lengths / np.median(lengths))[:, None] if WEIGHT_BY_INTERVAL else \
        np.ones((len(lengths), 1))
    evaluations = 0

    def residuals(log_c):
        nonlocal evaluations
        evaluations += 1
        tangential, normal = np.exp(log_c)
        torques = predicted_joint_torques(model, _ground(kind, float(tangential), float(normal)),
                                          motion, rotor_inertia)
        # the model's torque averaged over each fit interval, as the efforts are
        integral = integrate.cumulative_trapezoid(torques, step_times, axis=0, initial=0.0)
        ends = np.column_stack([np.interp(t[bounds], step_times, integral[:, j])
                                for j in range(torques.shape[1])])
        means = (np.diff(ends, axis=0) / np.diff(t[bounds])[:, None])[resolved]
        return (weights * (means - measured)).ravel()

    low, high = np.log(C_BOUNDS)
    start = np.clip(np.log(np.asarray(initial, dtype=float)), low, high)
    result = optimize.least_squares(residuals, start, bounds=(low, high), x_scale=1.0,
                                    diff_step=1e-4)
    c_t, c_n = (float(v) for v in np.exp(result.x))
    dof = max(result.fun.size - 2, 1)
    variance = float(result.fun @ result.fun) / dof
    try:
        covariance = np.linalg.inv(result.jac.T @ result.jac) * variance   # of log C
        c_t_std, c_n_std = (float(math.sqrt(max(v, 0.0))) for v in np.diag(covariance))
    except np.linalg.LinAlgError:
        c_t_std = c_n_std = math.inf
    spread = weights * (measured - np.average(measured, axis=0, weights=weights[:, 0]))
    r_squared = 1.0 - float(result.fun @ result.fun) / float(np.sum(spread * spread))
    return FrictionEstimate(c_t=c_t, c_n=c_n, c_t_relative_std=c_t_std, c_n_relative_std=c_n_std,
                            r_squared=r_squared,
                            rms_residual=float(math.sqrt(np.mean(
                                (result.fun.reshape(measured.shape) / weights) ** 2))),
                            samples=int(fitted.sum()), evaluations=evaluations,
                            success=bool(result.success), message=str(result.message),
                            kind=kind)


POOR_FIT_R_SQUARED = 0.9     # below: the model does not explain the torques (wrong model?)


class JointStateWindow:
    """The last ``window_s`` seconds (message stamps) of joint states for the estimator,
    and when the next estimate is due (every ``period_s`` seconds of stamps, so a bag
    played fast or a slow sim gives the same estimates as real time).

    push() refuses a sample with non-finite values (counted in ``refused``, reason in
    ``last_refusal``: the window keeps the good ones); a stamp that goes back (a bag
    looped, a sim reset) restarts the window.
    """

    def __init__(self, window_s: float, period_s: float):
        for name, value in (('window_s', window_s), ('period_s', period_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be > 0 s, got {value!r}')
        self.window_s, self.period_s = float(window_s), float(period_s)
        # A deque: the oldest sample leaves at nearly every push (100 Hz).
        self._samples: collections.deque = collections.deque()
        self._estimated_at = -math.inf
        self.refused = 0
        self.restarts = 0
        self.last_refusal = ''

    def push(self, t: float, q, dq, tau) -> None:
        values = [np.asarray(x, dtype=float) for x in (q, dq, tau)]
        if not all(np.all(np.isfinite(v)) for v in values) or not math.isfinite(t):
            self.refused += 1
            self.last_refusal = f'joint state at {t:.3f} s has non-finite values'
            return
        if self._samples and t <= self._samples[-1][0]:
            self.restarts += 1
            self._samples.clear()
            self._estimated_at = -math.inf
        self._samples.append((float(t), *values))
        # The oldest sample goes once the next one still spans the window: the window is
        # at least window_s long (a missing sample lengthens it by its gap).
        while len(self._samples) > 1 and self._samples[-1][0] - self._samples[1][0] >= self.window_s:
            self._samples.popleft()

    @property
    def span_s(self) -> float:
        return self._samples[-1][0] - self._samples[0][0] if self._samples else 0.0

    @property
    def last_stamp_s(self) -> float | None:
        return self._samples[-1][0] if self._samples else None

    def due(self) -> bool:
        """A full window, and ``period_s`` of stamps since the last estimate."""
        return (self.span_s >= self.window_s - 1e-9
                and self._samples[-1][0] - self._estimated_at >= self.period_s - 1e-9)

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, q, dq, tau) of the window; the next estimate is due ``period_s`` later."""
        self._estimated_at = self._samples[-1][0]
        t = np.array([s[0] for s in self._samples])
        return (t, *(np.array([s[k] for s in self._samples]) for k in (1, 2, 3)))


def estimate_status(estimate: FrictionEstimate | None, error: str | None) -> tuple[str, str]:
    """('ok' | 'poor fit' | 'no estimate', reason) for the diagnostics of a node."""
    if error:
        return 'no estimate', error
    if estimate is None:
        return 'no estimate', 'waiting for a full window of joint states'
    if not estimate.success or estimate.r_squared < POOR_FIT_R_SQUARED:
        return 'poor fit', (f'R^2 {estimate.r_squared:.3f} (below {POOR_FIT_R_SQUARED}) or the '
                            f'fit did not converge: {estimate.message}')
    if estimate.kind == 'coulomb':
        return 'ok', f'mu_T {estimate.c_t:.4g}, mu_N {estimate.c_n:.4g}, R^2 {estimate.r_squared:.4f}'
    return 'ok', f'C_T {estimate.c_t:.4g} 1/s, C_N {estimate.c_n:.4g} 1/s, R^2 {estimate.r_squared:.4f}'
