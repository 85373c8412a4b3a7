"""Dynamics benchmark: real-time factors, batched throughput, Pinocchio side by side, cost vs n.

All figures are measured in this one run and printed as ratios. Times are CPU
seconds of this process (``time.process_time``): the machine is shared, and
wall-clock ratios move with the other users' load; wall times are printed too.

BLAS runs on one thread (set below, before NumPy loads).

1. Single rollout, n = 9, 1 kHz fixed step: kinematic (RK4 on the base) with
   viscous and Coulomb friction, servo mode (second-order Störmer–Verlet), and the sim
   node's ``SnakeStepper.step`` / ``step_many``: simulated seconds per CPU second
   (x real time). The servo step itself: the reference ``servo_step`` against the
   single-state ``ServoStepWorkspace.step`` on the same references, and the
   workspace against the one of commit ``BEFORE_COMMIT`` (semi-implicit Euler,
   loaded from git into this process), all in the same run.
2. Batched rollouts (``rollout_batch``): link-steps per second against the
   single-rollout loop.
3. Against a compiled peer on the same chain: Pinocchio's ``aba`` / ``rnea``
   called from a Python loop with the same ground friction, against our step
   and our recursive algorithms.
4. Cost per step against n (kinematic rollout and servo step).

Usage: ``python benchmarks/bench_dynamics.py [--quick] [--json]``.
"""
from __future__ import annotations

import os

# One core, as the figures claim: a multithreaded BLAS on a shared 2-core machine makes
# the tall products of the batched path ~10x slower, not faster. Must precede numpy.
for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402

import numpy as np  # noqa: E402

from snake_description.description import load_description  # noqa: E402
from snake_gait.core import PAPER_EFFICIENT_GAIT, serpenoid  # noqa: E402
from snake_sim.core import SnakeStepper, chain, dynamics  # noqa: E402
from snake_sim.core.friction import FrictionModel  # noqa: E402
from snake_sim.core.integrators import ServoStepWorkspace, servo_step  # noqa: E402
from snake_sim.core.model import SnakeModel, absolute_from_generalized, generalized_force_from_absolute  # noqa: E402
from snake_sim.core.pinocchio_chain import pinocchio_chain  # noqa: E402
from snake_sim.core.rollout import rollout_batch, simulate  # noqa: E402
from snake_sim.core.servo import ServoModel  # noqa: E402
from snake_sim.core.spatial import to_pinocchio  # noqa: E402

DESCRIPTION = load_description()
SURFACE = DESCRIPTION.surface()
SERVO = ServoModel.from_description(DESCRIPTION)
DT = 1e-3
# The servo step before the second-order integrator (issue 11 item 2): semi-implicit Euler.
BEFORE_COMMIT = 'd1e8ad4'


def timed(fn, repeat=1):
    """(best CPU seconds, wall seconds of that run, result) over ``repeat`` runs."""
    best = None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        if best is None or cpu < best[0]:
            best = (cpu, wall, result)
    return best


def single_rollouts(duration, figures):
    model = SnakeModel.from_description(DESCRIPTION)
    cases = [('kinematic_viscous', 'kinematic', 'viscous'), ('kinematic_coulomb', 'kinematic', 'coulomb'),
             ('servo_viscous', 'servo', 'viscous')]
    print(f'1. single rollout, n = {model.n_links}, dt = {DT * 1e3:g} ms, {duration:g} s simulated')
    for name, mode, kind in cases:
        friction = FrictionModel.from_surface(SURFACE, kind=kind)
        run = functools.partial(simulate, model, friction, PAPER_EFFICIENT_GAIT, duration=duration, mode=mode,
                                servo=SERVO)
        cpu, wall, _ = timed(run, repeat=2)
        per_step = cpu / (duration / DT) * 1e6
        figures[f'realtime_{name}'] = duration / cpu
        figures[f'us_per_step_{name}'] = per_step
        print(f'   {name:20s} {duration / cpu:7.1f} x real time  ({per_step:6.1f} us/step CPU, '
              f'{duration / wall:6.1f} x by wall clock)')
    steps = int(duration / DT)
    q_refs, dq_refs = gait_references(model.n_joints, steps)
    before = committed_integrators()
    for kind in ('viscous', 'coulomb'):
        friction = FrictionModel.from_surface(SURFACE, kind=kind)
        reference, fast = servo_step_loops(model, friction, q_refs[:2000], dq_refs[:2000])
        figures[f'us_per_step_servo_step_reference_{kind}'] = reference
        figures[f'us_per_step_servo_step_workspace_{kind}'] = fast
        figures[f'speedup_servo_step_{kind}'] = reference / fast
        print(f'   servo step {kind:8s}: reference servo_step {reference:6.1f} us, ServoStepWorkspace.step '
              f'{fast:6.1f} us ({reference / fast:4.1f} x faster)')
        if before is not None:
            old, fast = before_after_loops(before, model, friction, q_refs[:2000], dq_refs[:2000])
            figures[f'us_per_step_servo_step_workspace_{kind}_before'] = old
            figures[f'us_per_step_servo_step_workspace_{kind}_now'] = fast
            figures[f'ratio_servo_step_workspace_{kind}_now_over_before'] = fast / old
            print(f'   servo step {kind:8s}: workspace at {BEFORE_COMMIT} (semi-implicit Euler) '
                  f'{old:6.1f} us, now {fast:6.1f} us (now / before = {fast / old:4.2f})')
    stepper = SnakeStepper(DESCRIPTION, SURFACE)
    z0, _ = gait_start(model)

    def run_stepper():
        stepper.reset(np.diff(z0[2:]), (0.0, 0.0, z0[2]))
        for q, dq in zip(q_refs, dq_refs):
            stepper.step(q, dq)

    def run_stepper_blocks(block=10):
        stepper.reset(np.diff(z0[2:]), (0.0, 0.0, z0[2]))
        for k in range(0, steps, block):
            stepper.step_many(q_refs[k:k + block], dq_refs[k:k + block])
    for name, run in (('stepper', run_stepper), ('stepper_many10', run_stepper_blocks)):
        cpu, wall, _ = timed(run, repeat=2)
        figures[f'realtime_{name}'] = duration / cpu
        figures[f'us_per_step_{name}'] = cpu / steps * 1e6
        label = 'SnakeStepper.step' if name == 'stepper' else 'step_many, 10 a call'
        print(f'   {label:20s} {duration / cpu:7.1f} x real time  ({cpu / steps * 1e6:6.1f} us/step CPU)')


def gait_start(model):
    """(z, zd): at rest, joints on the serpenoid at t = 0, mean heading 0 (as the rollouts start)."""
    q0 = serpenoid(0.0, PAPER_EFFICIENT_GAIT, model.n_joints)[0]
    headings = np.concatenate([[0.0], np.cumsum(q0)])
    return np.concatenate([[0.0, 0.0], headings - headings.mean()]), np.zeros(model.nv)


def gait_references(n_joints, steps):
    """(q_ref, dq_ref), each (steps, n_joints), of the paper gait at t = dt, 2 dt, ..."""
    q, dq, _ = serpenoid(DT * np.arange(1, steps + 1), PAPER_EFFICIENT_GAIT, n_joints)
    return q, dq


def servo_step_loops(model, friction, q_refs, dq_refs):
    """CPU us per step of the reference and the workspace servo step following the same gait."""
    workspace = ServoStepWorkspace(model, friction, SERVO, DT)

    def loop(step):
        z, zd = gait_start(model)
        zd_prev, q_start, dq_start = zd, q_refs[0], dq_refs[0]
        for q, dq in zip(q_refs, dq_refs):
            z, zd_new, _ = step(z, zd, q, dq, q_start, dq_start, zd_prev)
            zd_prev, zd, q_start, dq_start = zd, zd_new, q, dq
        return z

    cpu_ref, _, z_ref = timed(lambda: loop(functools.partial(_reference_step, model, friction)))
    cpu_fast, _, z_fast = timed(lambda: loop(workspace.step), repeat=3)
    assert np.allclose(z_ref, z_fast, rtol=0, atol=1e-9), 'workspace step and servo_step disagree'
    return cpu_ref / len(q_refs) * 1e6, cpu_fast / len(q_refs) * 1e6


def batched(duration, batches, figures):
    n = DESCRIPTION.n_links
    rng = np.random.default_rng(0)
    print(f'2. batched rollouts (rollout_batch), {duration:g} s simulated, link-steps/s vs the single loop')
    for mode, kind, single_key in (('kinematic', 'viscous', 'kinematic_viscous'),
                                   ('kinematic', 'coulomb', 'kinematic_coulomb'),
                                   ('servo', 'viscous', 'servo_viscous')):
        single_rate = n / (figures[f'us_per_step_{single_key}'] * 1e-6)
        for size in batches[mode if kind == 'viscous' else 'coulomb']:
            params = np.column_stack([rng.uniform(0.3, 0.7, size), rng.uniform(0.5, 1.0, size),
                                      rng.uniform(-0.1, 0.1, size), rng.uniform(3.0, 6.0, size)])
            cpu, wall, _ = timed(functools.partial(rollout_batch, DESCRIPTION, params, SURFACE, duration, DT,
                                                   mode=mode, friction=kind))
            rate = size * n * duration / DT / cpu
            figures[f'link_steps_per_s_{mode}_{kind}_b{size}'] = rate
            figures[f'batch_speedup_{mode}_{kind}_b{size}'] = rate / single_rate
            print(f'   {mode:9s} {kind:8s} B = {size:4d}: {rate:10.3g} link-steps/s = '
                  f'{rate / single_rate:6.1f} x the single loop '
                  f'({size * duration / cpu:7.1f} rollout-s per CPU s)')


def against_pinocchio(steps, figures):
    model = SnakeModel.from_description(DESCRIPTION)
    friction = FrictionModel.from_surface(SURFACE)
    pin, pm, data = pinocchio_chain(model)
    rng = np.random.default_rng(1)
    q0, v0 = rng.uniform(-0.5, 0.5, model.nq), 0.3 * rng.normal(size=model.nv)
    zero_joints = np.zeros(model.nv)
    print(f'3. against Pinocchio {pin.__version__} (compiled) on the same chain, n = {model.n_links}')

    def pin_loop():
        # Forward dynamics with the same ground friction, semi-implicit Euler, no joint torque.
        q, v = q0.copy(), v0.copy()
        for _ in range(steps):
            pin.forwardKinematics(pm, data, q, v)
            body = np.array([[data.v[i + 1].angular[2], *data.v[i + 1].linear[:2]] for i in range(model.nv)])
            f_ext, _ = dynamics.friction_body_forces(model, friction, body)
            fext = [pin.Force.Zero()] + [pin.Force(to_pinocchio(f)) for f in f_ext]
            v = v + DT * pin.aba(pm, data, q, v, zero_joints, fext)
            q = q + DT * v
        return q

    def ours_recursive():
        q, v = q0.copy(), v0.copy()
        for _ in range(steps):
            f_ext, _ = dynamics.friction_body_forces(model, friction, dynamics.body_velocities(model, q, v))
            v = v + DT * dynamics.aba(model, q, v, zero_joints, f_ext)
            q = q + DT * v
        return q

    no_torque = ServoModel(kp=0.0, kd=0.0, torque_limit=1.0, velocity_limit=1e9)
    workspace = ServoStepWorkspace(model, friction, no_torque, DT)

    def ours_closed_form():
        z, zd = absolute_from_generalized(q0), absolute_from_generalized(v0)
        zero = np.zeros(model.n_joints)
        for _ in range(steps):
            z, zd, _ = workspace.step(z, zd, zero, zero)
        return z

    pin_cpu, _, q_pin = timed(pin_loop)
    rec_cpu, _, q_rec = timed(ours_recursive)
    closed_cpu, _, z_closed = timed(ours_closed_form)
    assert np.allclose(q_pin, q_rec, atol=1e-9), 'Pinocchio and our aba disagree'
    per = {name: cpu / steps * 1e6 for name, cpu in (('pin_aba_loop', pin_cpu), ('our_aba_loop', rec_cpu),
                                                     ('our_servo_step', closed_cpu))}
    figures.update({f'us_per_step_{k}': v for k, v in per.items()})
    figures['ratio_pin_aba_over_our_step'] = per['pin_aba_loop'] / per['our_servo_step']
    print(f'   forward step with friction: Pinocchio aba loop {per["pin_aba_loop"]:6.1f} us, '
          f'our recursive aba '
          f'{per["our_aba_loop"]:7.1f} us, our closed-form step {per["our_servo_step"]:6.1f} us '
          f'(Pinocchio / ours = {figures["ratio_pin_aba_over_our_step"]:.2f})')

    # Inverse dynamics of a whole trajectory (the kinematic mode's joint torques).
    t = DT * np.arange(steps)
    q_joint, dq_joint, ddq_joint = serpenoid(t, PAPER_EFFICIENT_GAIT, model.n_joints)
    q = np.column_stack([rng.normal(size=(steps, 3)) * 0.1, q_joint])
    v = np.column_stack([rng.normal(size=(steps, 3)) * 0.1, dq_joint])
    a = np.column_stack([rng.normal(size=(steps, 3)), ddq_joint])

    def pin_rnea():
        out = np.empty_like(q)
        for k in range(steps):
            pin.forwardKinematics(pm, data, q[k], v[k])
            body = np.array([[data.v[i + 1].angular[2], *data.v[i + 1].linear[:2]] for i in range(model.nv)])
            f_ext, _ = dynamics.friction_body_forces(model, friction, body)
            out[k] = pin.rnea(pm, data, q[k], v[k], a[k], [pin.Force.Zero()] + [pin.Force(to_pinocchio(f))
                                                                                for f in f_ext])
        return out

    def our_rnea():
        f_ext, _ = dynamics.friction_body_forces(model, friction, dynamics.body_velocities(model, q, v))
        return dynamics.rnea(model, q, v, a, f_ext)

    def our_closed():
        z, zd, zdd = (absolute_from_generalized(x) for x in (q, v, a))
        cos, sin = np.cos(z[:, 2:]), np.sin(z[:, 2:])
        force, _ = chain.friction_force(model, friction, chain.link_velocities(model, zd, cos, sin), cos, sin)
        return generalized_force_from_absolute(chain.mass_times(model, cos, sin, zdd)
                                               + chain.bias_force(model, cos, sin, zd[:, 2:]) - force)
    cpu_pin, _, tau_pin = timed(pin_rnea)
    cpu_rnea, _, tau_rnea = timed(our_rnea, repeat=3)
    cpu_closed, _, tau_closed = timed(our_closed, repeat=3)
    assert np.allclose(tau_pin, tau_rnea, atol=1e-9) and np.allclose(tau_pin, tau_closed, atol=1e-9)
    per = {'pin_rnea_loop': cpu_pin, 'our_rnea_vectorised': cpu_rnea,
           'our_closed_form_vectorised': cpu_closed}
    figures.update({f'us_per_sample_{k}': c / steps * 1e6 for k, c in per.items()})
    figures['ratio_pin_rnea_over_our_rnea'] = cpu_pin / cpu_rnea
    print(f'   inverse dynamics with friction over {steps} samples: '
          f'Pinocchio rnea loop {cpu_pin / steps * 1e6:6.2f} '
          f'us/sample, our rnea vectorised over time {cpu_rnea / steps * 1e6:6.2f} us, closed form '
          f'{cpu_closed / steps * 1e6:6.2f} us (Pinocchio / our rnea = {cpu_pin / cpu_rnea:.1f})')


def cost_versus_n(duration, sizes, figures):
    print('4. cost per step against n (CPU us per step; per link in brackets)')
    friction = FrictionModel.from_surface(SURFACE)
    for n in sizes:
        description = DESCRIPTION.with_overrides(n_links=n)
        model = SnakeModel.from_description(description)
        rollout = functools.partial(simulate, model, friction, PAPER_EFFICIENT_GAIT, duration=duration)
        cpu, _, _ = timed(rollout, repeat=2)
        kin = cpu / (duration / DT) * 1e6
        reference, servo = servo_step_loops(model, friction, *gait_references(model.n_joints, 500))
        figures[f'us_per_step_kinematic_n{n}'] = kin
        figures[f'us_per_step_servo_n{n}'] = servo
        figures[f'us_per_step_servo_reference_n{n}'] = reference
        print(f'   n = {n:3d}: kinematic rollout {kin:7.1f} us ({kin / n:5.2f}), servo step {servo:7.1f} us '
              f'({servo / n:5.2f}), reference servo_step {reference:7.1f} us')


def _reference_step(model, friction, z, zd, q, dq, q_start, dq_start, zd_prev):
    return servo_step(model, friction, SERVO, z, zd, q, dq, DT, q_start=q_start, dq_start=dq_start,
                      zd_prev=zd_prev)


def committed_integrators(commit=BEFORE_COMMIT):
    """The integrators module of ``commit``, loaded from git into this process (None without git)."""
    root = pathlib.Path(__file__).resolve().parents[1]
    try:
        source = subprocess.run(['git', 'show', f'{commit}:snake_sim/snake_sim/core/integrators.py'],
                                cwd=root, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        print(f'   (commit {commit} not available: no before/after comparison)')
        return None
    module = types.ModuleType(f'snake_sim.core._integrators_{commit}')
    module.__package__ = 'snake_sim.core'
    exec(compile(source, f'{commit}:integrators.py', 'exec'), module.__dict__)
    return module


def before_after_loops(before, model, friction, q_refs, dq_refs, rounds=7):
    """CPU us per step of the workspace of ``before`` (``step(z, zd, q_ref, dq_ref)``) and of the
    current one on the same gait: best of ``rounds``, the two alternating (a shared machine's load
    then weighs on both alike)."""
    old_workspace = before.ServoStepWorkspace(model, friction, SERVO, DT)
    workspace = ServoStepWorkspace(model, friction, SERVO, DT)

    def old_loop():
        z, zd = gait_start(model)
        for q, dq in zip(q_refs, dq_refs):
            z, zd, _ = old_workspace.step(z, zd, q, dq)
        return z

    def new_loop():
        z, zd = gait_start(model)
        zd_prev, q_start, dq_start = zd, q_refs[0], dq_refs[0]
        for q, dq in zip(q_refs, dq_refs):
            z, zd_new, _ = workspace.step(z, zd, q, dq, q_start, dq_start, zd_prev)
            zd_prev, zd, q_start, dq_start = zd, zd_new, q, dq
        return z
    best = [np.inf, np.inf]
    for _ in range(rounds):
        for i, loop in enumerate((old_loop, new_loop)):
            best[i] = min(best[i], timed(loop)[0])
    return best[0] / len(q_refs) * 1e6, best[1] / len(q_refs) * 1e6


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs (a smoke test)')
    parser.add_argument('--json', action='store_true', help='also print the figures as one JSON object')
    args = parser.parse_args(argv)
    duration = 7.0 if args.quick else 21.0
    figures = {}
    single_rollouts(duration, figures)
    batches = {'kinematic': [64] if args.quick else [16, 64, 256],
               'coulomb': [16] if args.quick else [16, 64], 'servo': [16] if args.quick else [16, 64]}
    batched(7.0, batches, figures)
    against_pinocchio(500 if args.quick else 2000, figures)
    cost_versus_n(7.0, [3, 5, 9, 17] if args.quick else [3, 5, 9, 17, 33], figures)
    if args.json:
        print(json.dumps(figures))


if __name__ == '__main__':
    main()
