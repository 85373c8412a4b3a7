"""Whole rollouts of a serpenoid gait: single (fixed step or adaptive scipy) and batched.

A rollout starts at rest with the joints on the serpenoid at t = 0 and link 1
turned so that the mean body heading is 0 (the body points along world +x).
The run is processed in chunks of steps: the state is advanced, then every
sample of the chunk is evaluated at once (torques, powers, energy) and added
to the whole-period averages (:mod:`.energy`).

Gait parameters as arrays: ``params_array`` has shape (B, 4), columns
``alpha`` (rad), ``beta`` (rad), ``gamma`` (rad), ``omega`` (rad/s), as in
``snake_gait.core.SerpenoidParams``.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from snake_gait.core import SerpenoidParams, joint_phase_offsets, serpenoid_at_phase

from . import kinematic
from .energy import MIN_SKIP_PERIODS, WindowAverages, averaging_window, sample_series
from .friction import FrictionModel
from .integrators import ServoStepWorkspace, servo_acceleration, servo_step
from .model import SnakeModel
from .servo import ServoModel

MODES = ('kinematic', 'servo')
INTEGRATORS = ('fixed', 'adaptive')
DEFAULT_CHUNK_STEPS = 500
# Batches: shorter chunks keep the (samples x B x n) temporaries in cache, and the
# averages are taken from every 10th step (200 samples per period at omega = 3 rad/s;
# the integrands are smooth and periodic, so this changes them by < 1e-8 relative).
BATCH_CHUNK_STEPS = 50
BATCH_SAMPLE_EVERY = 10
TRAJECTORY_KEYS = ('t', 'base_x', 'base_y', 'base_heading', 'base_velocity', 'joint_positions',
                   'joint_velocities',
                   'joint_torques', 'joint_reference', 'com_x', 'com_y', 'com_vx', 'com_vy',
                   'heading', 'power_in', 'power_loss', 'kinetic_energy')


@dataclasses.dataclass(frozen=True)
class RolloutResult:
    """summary: the averaged figures (see :func:`energy.WindowAverages.summary`), floats;
    trajectory: time series (arrays, first axis time; see TRAJECTORY_KEYS) or None;
    wall_time: s spent computing."""
    summary: dict
    trajectory: dict | None
    wall_time: float


def params_array(params) -> np.ndarray:
    """(B, 4) [alpha, beta, gamma, omega] from SerpenoidParams, a sequence of them, or an array."""
    if isinstance(params, SerpenoidParams):
        params = [params]
    if len(params) and isinstance(params[0], SerpenoidParams):
        params = [(p.alpha, p.beta, p.gamma, p.omega) for p in params]
    array = np.atleast_2d(np.asarray(params, dtype=float))
    if array.ndim != 2 or array.shape[1] != 4:
        raise ValueError(f'gait parameters must have shape (B, 4) [alpha, beta, gamma, omega], '
                         f'got {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError('gait parameters must be finite')
    if np.any(array[:, 0] < 0):
        raise ValueError('alpha must be >= 0')
    return array


def joint_reference(params: np.ndarray, t: np.ndarray, n_joints: int):
    """Serpenoid (q, dq, ddq), each (T, B, n_joints), for params (B, 4) at times t (T,) s."""
    alpha, beta, gamma, omega = (params[:, i, None] for i in range(4))
    phase = omega * t[:, None, None] + joint_phase_offsets(n_joints, beta)
    return serpenoid_at_phase(phase, alpha, gamma, omega)


class _Recorder:
    """Collects the trajectory chunk by chunk (single rollouts only)."""

    def __init__(self):
        self.parts = {key: [] for key in TRAJECTORY_KEYS}

    def add(self, t, z, zd, tau, q_ref, series, count):
        take = {
            't': t, 'base_x': z[..., 0], 'base_y': z[..., 1], 'base_heading': z[..., 2],
            'base_velocity': zd[..., :3],
            'joint_positions': np.diff(z[..., 2:], axis=-1),
            'joint_velocities': np.diff(zd[..., 2:], axis=-1),
            'joint_torques': tau, 'joint_reference': q_ref,
        }
        take.update({key: series[key] for key in TRAJECTORY_KEYS if key in series})
        for key, value in take.items():
            self.parts[key].append(np.asarray(value)[:count])

    def result(self) -> dict:
        out = {}
        for key, parts in self.parts.items():
            array = np.concatenate(parts)
            out[key] = array[:, 0] if array.ndim > 1 and key != 't' else array
        return out


class _Rollouts:
    """Shared set-up and chunked processing of B rollouts of one model."""

    def __init__(self, model: SnakeModel, friction: FrictionModel, params, duration: float, dt: float,
                 skip_periods: float, servo: ServoModel | None, chunk_steps: int, record: bool,
                 sample_every: int = 1):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be > 0, got {dt}')
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f'duration must be > 0, got {duration}')
        self.model, self.friction, self.servo = model, friction, servo
        self.params = params_array(params)
        # Whole steps covering `duration` (rounded up; 1e-6 step of slack for float noise), so
        # a window ending exactly at `duration` (e.g. a whole number of periods) is never cut.
        self.dt, self.n_steps = dt, math.ceil(duration / dt - 1e-6)
        if isinstance(sample_every, bool) or not isinstance(sample_every, int) or sample_every < 1:
            raise ValueError(f'sample_every must be an integer >= 1, got {sample_every!r}')
        self.start, self.end, self.periods = averaging_window(self.params[:, 3], self.n_steps * dt, dt,
                                                              skip_periods)
        # Samples (for the averages, the energy balance and the trajectory) every
        # `every` steps; the run is extended by fewer than `every` steps so that its
        # last step is a sample (the averaging windows lie within the steps above).
        self.every = sample_every
        self.n_steps = -(-self.n_steps // sample_every) * sample_every
        self.averages = WindowAverages(self.start, self.end, self.n_steps // self.every, dt * self.every,
                                       self.periods)
        self.chunk_steps = max(1, chunk_steps // self.every) * self.every
        self.recorder = _Recorder() if record else None
        self.rotor = servo.rotor_inertia if servo is not None else 0.0

    def chunks(self):
        for k0 in range(0, self.n_steps, self.chunk_steps):
            yield k0, min(k0 + self.chunk_steps, self.n_steps)

    def reference(self, k0, k1, per_step: int):
        """Joint reference on the grid t = dt * (k0 .. k1) with ``per_step`` samples per step."""
        t = self.dt * np.arange(per_step * k0, per_step * k1 + 1) / per_step
        return t, joint_reference(self.params, t, self.model.n_joints)

    def samples(self, per_step: int = 1) -> slice:
        """The sampled steps of a chunk's grid with ``per_step`` points per step."""
        return slice(0, None, per_step * self.every)

    def initial_heading(self, q0):
        """theta_1 that makes the mean link heading zero, per rollout (B,)."""
        return -kinematic.relative_headings(q0).mean(axis=-1)

    def add(self, k0, k1, t, z, zd, tau, q_ref):
        """Samples of steps k0, k0 + every, .., k1 (first axis)."""
        series = sample_series(self.model, self.friction, z, zd, tau, q_ref, self.rotor)
        last = k1 == self.n_steps
        self.averages.add(k0 // self.every, series, include_last=last)
        if self.recorder is not None:
            count = len(t) if last else len(t) - 1
            self.recorder.add(t, z, zd, tau, q_ref, series, count)

    def result(self, wall_start: float):
        summary = self.averages.summary(self.model, self.friction, self.params[:, 0], self.periods)
        trajectory = self.recorder.result() if self.recorder is not None else None
        return summary, trajectory, time.perf_counter() - wall_start


def _kinematic_fixed(run: _Rollouts, scalar: bool):
    """RK4 on the base momentum, shape terms on a half-step grid (see :mod:`.kinematic`)."""
    model, friction, dt = run.model, run.friction, run.dt
    h = pose = None
    for k0, k1 in run.chunks():
        t, (q, dq, ddq) = run.reference(k0, k1, 2)
        psi, dpsi, ddpsi = (kinematic.relative_headings(x) for x in (q, dq, ddq))
        terms = kinematic.shape_terms(model, friction, psi, dpsi)            # leading (2K+1, B)
        if h is None:
            h = kinematic.initial_momentum(terms[0]).T                         # (3, B)
            heading = run.initial_heading(q[0])
            pose = np.stack([heading, np.zeros_like(heading), np.zeros_like(heading)])
        if scalar:
            rate = kinematic.rate_function(model, friction, terms[:, 0], scalar=True)
            hs, stages = kinematic.rk4_momentum(rate, h[:, 0].tolist(), k1 - k0, dt)
            hs, stages = hs[..., None], stages[..., None]
        else:
            rate = kinematic.rate_function(model, friction, terms, scalar=False)
            hs, stages = kinematic.rk4_momentum(rate, tuple(h), k1 - k0, dt)
        poses = kinematic.rk4_pose(stages, pose, dt)                           # (K+1, 3, B)
        h, pose = hs[-1], poses[-1]
        grid, steps = run.samples(2), run.samples(1)
        z, zd, tau = kinematic.reconstruct(model, friction, np.moveaxis(hs[steps], 1, -1),
                                           np.moveaxis(poses[steps], 1, -1), terms[grid], psi[grid],
                                           dpsi[grid], ddpsi[grid])
        run.add(k0, k1, t[grid], z, zd, tau, q[grid])


def _initial_servo_state(run: _Rollouts):
    q0 = joint_reference(run.params, np.zeros(1), run.model.n_joints)[0][0]   # (B, n_j)
    batch = run.params.shape[0]
    z = np.zeros((batch, run.model.nq))
    z[:, 2:] = run.initial_heading(q0)[:, None] + kinematic.relative_headings(q0)
    return z, np.zeros_like(z)


def _servo_fixed(run: _Rollouts):
    """Störmer–Verlet with implicit-midpoint velocity terms (:func:`integrators.servo_step`), the
    serpenoid reference at each step's start and end; one rollout takes the same step through
    :class:`integrators.ServoStepWorkspace` (no batch axis)."""
    model, friction, servo, dt = run.model, run.friction, run.servo, run.dt
    z, zd = _initial_servo_state(run)
    single = z.shape[0] == 1
    if single:
        advance, z, zd = ServoStepWorkspace(model, friction, servo, dt).step, z[0], zd[0]
    else:
        def advance(z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev):
            return servo_step(model, friction, servo, z, zd, q_ref, dq_ref, dt, q_start=q_start,
                              dq_start=dq_start, zd_prev=zd_prev)
    tau = zd_prev = None
    for k0, k1 in run.chunks():
        t, (q_ref, dq_ref, _) = run.reference(k0, k1, 1)
        if tau is None:
            # At rest at t = 0: the servo law there, and no earlier velocity to extrapolate from.
            tau = servo.torque(np.diff(z[..., 2:], axis=-1), np.zeros_like(q_ref[0]), q_ref[0], dq_ref[0])
            tau, zd_prev = (tau[0] if single else tau), zd
        zs, zds, taus = [z], [zd], [tau]
        q_steps, dq_steps = (q_ref[:, 0], dq_ref[:, 0]) if single else (q_ref, dq_ref)
        for i in range(1, k1 - k0 + 1):
            z, zd_new, tau = advance(z, zd, q_steps[i], dq_steps[i], q_steps[i - 1], dq_steps[i - 1], zd_prev)
            zd_prev, zd = zd, zd_new
            zs.append(z)
            zds.append(zd)
            taus.append(tau)
        if not np.all(np.isfinite(zd)):
            raise FloatingPointError(f'servo simulation diverged before t = {t[-1]:.3f} s; reduce dt')
        steps = run.samples()
        samples = (np.array(series[steps]) for series in (zs, zds, taus))
        if single:
            samples = (sample[:, None] for sample in samples)
        run.add(k0, k1, t[steps], *samples, q_ref[steps])


def _adaptive(run: _Rollouts, mode: str, rtol: float, atol: float):
    """scipy solve_ivp (DOP853) with dense output, sampled on the fixed grid."""
    from scipy.integrate import solve_ivp  # ~0.5 s to import: only when this path runs
    model, friction, servo = run.model, run.friction, run.servo
    params = run.params[:1]
    n_joints = model.n_joints
    if mode == 'kinematic':
        def rhs(t, y):
            q, dq, _ = joint_reference(params, np.array([t]), n_joints)
            return kinematic.base_rates(model, friction, kinematic.relative_headings(q[0, 0]),
                                        kinematic.relative_headings(dq[0, 0]), y)
        q0, dq0, _ = joint_reference(params, np.zeros(1), n_joints)
        start = kinematic.shape_terms(model, friction, kinematic.relative_headings(q0[0, 0]),
                                      kinematic.relative_headings(dq0[0, 0]))
        y0 = np.concatenate([kinematic.initial_momentum(start), run.initial_heading(q0[0]), [0.0, 0.0]])
    else:
        nq = model.nq

        def rhs(t, y):
            # State: z, zd, then the input and friction work (J), integrated by the solver
            # itself so that the energy balance does not depend on sampling.
            q, dq, _ = joint_reference(params, np.array([t]), n_joints)
            zd = y[nq:2 * nq]
            zdd, tau, friction_power = servo_acceleration(model, friction, servo, y[:nq], zd,
                                                          q[0, 0], dq[0, 0])
            return np.concatenate([zd, zdd, [tau @ np.diff(zd[2:]), -friction_power]])
        z0, zd0 = _initial_servo_state(run)
        y0 = np.concatenate([z0[0], zd0[0], [0.0, 0.0]])
    horizon = run.n_steps * run.dt
    # The servo's PD against light links is stiff (eigenvalues ~ -5e3 1/s): LSODA switches
    # to BDF there; the kinematic base equations are not stiff.
    method = 'DOP853' if mode == 'kinematic' else 'LSODA'
    solution = solve_ivp(rhs, (0.0, horizon), y0, method=method, rtol=rtol, atol=atol, dense_output=True)
    if not solution.success:
        raise RuntimeError(f'adaptive integration failed: {solution.message}')
    for k0, k1 in run.chunks():
        t, (q, dq, ddq) = run.reference(k0, k1, 1)
        steps = run.samples()
        t, q, dq, ddq = t[steps], q[steps], dq[steps], ddq[steps]
        states = solution.sol(t).T[:, None, :]                       # (K+1, 1, dim)
        if mode == 'kinematic':
            psi, dpsi, ddpsi = (kinematic.relative_headings(x) for x in (q, dq, ddq))
            terms = kinematic.shape_terms(model, friction, psi, dpsi)
            z, zd, tau = kinematic.reconstruct(model, friction, states[..., :3], states[..., 3:],
                                               terms, psi, dpsi, ddpsi)
        else:
            z, zd = states[..., :model.nq], states[..., model.nq:2 * model.nq]
            _, tau, _ = servo_acceleration(model, friction, servo, z, zd, q, dq)
        run.add(k0, k1, t, z, zd, tau, q)
    if mode == 'servo':
        run.averages.work_in[...], run.averages.work_loss[...] = solution.y[-2:, -1]
    return solution.nfev


def simulate(model: SnakeModel, friction: FrictionModel, params: SerpenoidParams, *, duration: float,
             dt: float = 1e-3, mode: str = 'kinematic', servo: ServoModel | None = None,
             integrator: str = 'fixed', skip_periods: float = MIN_SKIP_PERIODS, record: bool = False,
             rtol: float | None = None, atol: float = 1e-12,
             chunk_steps: int = DEFAULT_CHUNK_STEPS, sample_every: int = 1) -> RolloutResult:
    """One rollout of a serpenoid gait (SI units).

    mode: 'kinematic' (joints follow the serpenoid exactly, torques by inverse
    dynamics) or 'servo' (needs ``servo``; PD servos track the serpenoid).
    integrator: 'fixed' (RK4 for kinematic, Störmer–Verlet with implicit-midpoint velocity
    terms for servo, second order; step dt)
    or 'adaptive' (scipy solve_ivp, DOP853 for kinematic, LSODA for the stiff servo
    mode, rtol default 1e-10 / 1e-9, sampled every dt).
    duration: s; averages skip ``skip_periods`` gait periods (>= 2). record: keep the
    trajectory (every ``sample_every`` steps, as the averages).
    """
    _check_mode(mode, servo)
    if integrator not in INTEGRATORS:
        raise ValueError(f'integrator must be one of {INTEGRATORS}, got {integrator!r}')
    wall_start = time.perf_counter()
    run = _Rollouts(model, friction, params, duration, dt, skip_periods, servo, chunk_steps, record,
                    sample_every)
    if run.params.shape[0] != 1:
        raise ValueError('simulate() takes one gait; use rollout_batch() for several')
    extra = {}
    if integrator == 'adaptive':
        if rtol is None:
            rtol = 1e-10 if mode == 'kinematic' else 1e-9
        extra['function_evaluations'] = _adaptive(run, mode, rtol, atol)
    elif mode == 'kinematic':
        _kinematic_fixed(run, scalar=True)
    else:
        _servo_fixed(run)
    summary, trajectory, wall = run.result(wall_start)
    summary = {key: _scalar(value[0]) for key, value in summary.items()} | extra
    return RolloutResult(summary, trajectory, wall)


def rollout_batch(description, params_array, surface, duration: float, dt: float = 1e-3, *,
                  mode: str = 'kinematic', friction: str = 'viscous', paper_torque: bool = False,
                  skip_periods: float = MIN_SKIP_PERIODS, sample_every: int = BATCH_SAMPLE_EVERY,
                  chunk_steps: int = BATCH_CHUNK_STEPS) -> dict:
    """Advance B gaits together with the fixed-step integrator; per-rollout averaged figures.

    description: ``SnakeDescription`` (model, servo gains and limits); params_array:
    (B, 4) [alpha rad, beta rad, gamma rad, omega rad/s]; surface: ``Surface``;
    duration, dt: s; sample_every: the averages and the energy balance use every
    that many steps (the run is extended to a multiple of it). Returns a dict
    of arrays of shape (B,): the keys of
    :meth:`energy.WindowAverages.summary` (speed m/s, power_in W, power_loss W,
    kinetic_energy J, loss_ratio 1/s, ...) plus 'wall_time' (s, the whole batch, shape ()).
    """
    model = SnakeModel.from_description(description)
    friction_model = FrictionModel.from_surface(surface, kind=friction, paper_torque=paper_torque)
    servo = ServoModel.from_description(description)
    _check_mode(mode, servo)
    wall_start = time.perf_counter()
    run = _Rollouts(model, friction_model, params_array, duration, dt, skip_periods, servo, chunk_steps,
                    record=False, sample_every=sample_every)
    if mode == 'kinematic':
        _kinematic_fixed(run, scalar=False)
    else:
        _servo_fixed(run)
    summary, _, wall = run.result(wall_start)
    summary['wall_time'] = np.asarray(wall)
    return summary


def joint_states_of(trajectory: dict, every: int) -> tuple[np.ndarray, ...]:
    """(t s, q rad, dq rad/s, tau N*m) of a recorded fixed-step run (``simulate(...,
    record=True).trajectory``) as sim_node publishes its /joint_states: every
    ``every``-th step, the positions at that step, the velocities and torques averaged
    over the ``every`` steps before it (the first sample: its own values;
    :mod:`snake_description.interval_means`)."""
    def means(per_step):
        sums = np.cumsum(np.asarray(per_step, dtype=float), axis=0)[::every]
        return np.concatenate((np.asarray(per_step[:1], dtype=float),
                               np.diff(sums, axis=0) / every))
    return (np.asarray(trajectory['t'])[::every], np.asarray(trajectory['joint_positions'])[::every],
            means(trajectory['joint_velocities']), means(trajectory['joint_torques']))


def _check_mode(mode: str, servo) -> None:
    if mode not in MODES:
        raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
    if mode == 'servo' and servo is None:
        raise ValueError("mode 'servo' needs a ServoModel")


def _scalar(value):
    value = np.asarray(value)
    return int(value) if value.dtype.kind == 'i' else float(value)
