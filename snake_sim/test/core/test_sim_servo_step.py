"""The single-state servo step (ServoStepWorkspace) against the reference servo_step and crba/rnea."""
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams, serpenoid
from snake_sim.core import SnakeStepper, chain, dynamics, integrators
from snake_sim.core.friction import FrictionModel
from snake_sim.core.integrators import ServoStepWorkspace, servo_step
from snake_sim.core.model import SnakeModel, absolute_from_generalized, generalized_from_absolute
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
SURFACE = DESCRIPTION.surface()
MODEL = SnakeModel.from_description(DESCRIPTION)
SERVO = ServoModel.from_description(DESCRIPTION)
DT = 1e-3


def random_case(rng, model, scale):
    """A random state, previous velocity, end and start reference: the arguments of
    ``ServoStepWorkspace.step``; larger scales push joints onto the torque-speed envelope."""
    z = np.concatenate([rng.normal(size=2), rng.uniform(-np.pi, np.pi, model.n_links)])
    zd = scale * rng.normal(size=model.nv)
    zd_prev = zd + 0.05 * scale * rng.normal(size=model.nv)
    q_ref = np.diff(z[2:]) + 0.2 * scale * rng.normal(size=model.n_joints)
    dq_ref = np.diff(zd[2:]) + scale * rng.normal(size=model.n_joints)
    q_start = q_ref - DT * dq_ref + 1e-3 * scale * rng.normal(size=model.n_joints)
    dq_start = dq_ref + 0.05 * scale * rng.normal(size=model.n_joints)
    return z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev


def reference_step(model, friction, servo, z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev):
    """servo_step with the workspace's argument order."""
    return servo_step(model, friction, servo, z, zd, q_ref, dq_ref, DT, q_start=q_start, dq_start=dq_start,
                      zd_prev=zd_prev)


@pytest.fixture
def active_set_calls(monkeypatch):
    """Counts the steps that leave the PD fast path for the reference active-set pass."""
    calls = []
    reference = integrators._active_set_solve

    def counted(*args):
        calls.append(1)
        return reference(*args)
    monkeypatch.setattr(integrators, '_active_set_solve', counted)
    return calls


@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
@pytest.mark.parametrize('paper_torque', [False, True])
@pytest.mark.parametrize('rotor_inertia', [0.0, 2e-4])
@pytest.mark.parametrize('n_links', [2, 9])
def test_workspace_step_equals_servo_step(kind, paper_torque, rotor_inertia, n_links, active_set_calls):
    model = SnakeModel.from_description(DESCRIPTION.with_overrides(n_links=n_links))
    friction = FrictionModel.from_surface(SURFACE, kind=kind, paper_torque=paper_torque)
    servo = ServoModel(SERVO.kp, SERVO.kd, SERVO.torque_limit, SERVO.velocity_limit, rotor_inertia)
    workspace = ServoStepWorkspace(model, friction, servo, DT)
    rng = np.random.default_rng(n_links)
    cases, general = 60, 0
    for trial in range(cases):
        case = random_case(rng, model, scale=(0.05, 0.5, 4.0)[trial % 3])
        expected = reference_step(model, friction, servo, *case)
        before = len(active_set_calls)
        got = workspace.step(*case)
        general += len(active_set_calls) - before
        for name, value, reference in zip(('z', 'zd', 'tau'), got, expected):
            assert value.shape == reference.shape, name
            np.testing.assert_allclose(value, reference, rtol=1e-10, atol=1e-10, err_msg=name)
    assert 0 < general < cases, 'both the PD fast path and the active-set pass must run'


@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
def test_workspace_step_equals_servo_step_at_the_joint_stops(kind, active_set_calls):
    """Joints near, at and past the mechanical stops (ServoModel.stop_lines): both paths
    push them back alike; the workspace leaves its fast path for every such step."""
    friction = FrictionModel.from_surface(SURFACE, kind=kind)
    workspace = ServoStepWorkspace(MODEL, friction, SERVO, DT)
    rng = np.random.default_rng(11)
    touching = 0
    for _ in range(40):
        z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev = random_case(rng, MODEL, scale=0.5)
        sides = rng.choice([-1, 1], MODEL.n_joints)
        joints = SERVO.stop_angle * rng.uniform(0.97, 1.05, MODEL.n_joints) * sides
        z[2:] = z[2] + np.r_[0.0, np.cumsum(joints)]
        q_ref = np.clip(joints, -SERVO.stop_angle, SERVO.stop_angle)
        stop_a, _ = SERVO.stop_lines(joints, np.diff(zd[2:]), DT)
        touching += bool(stop_a.any())
        before = len(active_set_calls)
        got = workspace.step(z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev)
        expected = reference_step(MODEL, friction, SERVO, z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev)
        assert stop_a.any() <= (len(active_set_calls) > before), 'a stop on the fast path'
        for name, value, reference in zip(('z', 'zd', 'tau'), got, expected):
            np.testing.assert_allclose(value, reference, rtol=1e-10, atol=1e-10, err_msg=name)
    assert touching > 20


def test_fast_path_equals_crba_rnea_step():
    """The PD step written with the recursive algorithms in generalised coordinates:
    at q_h = q + dt/2 v, with friction's damping matrix ``K`` (columns ``rnea(q_h, 0, 0, f_ext(e_j))``,
    viscous only; Coulomb friction is explicit at w), ``c = rnea(q_h, w, 0, f_ext(w) or none)``,
    ``(M(q_h) + dt/2 K + dt (kd/2 + dt kp/4) I_joints) v_new = (M - dt/2 K) v - dt c + dt [0, pd_a]``,
    ``q_new = q + dt/2 (v + v_new)`` and the torque the PD law at the end state."""
    rng = np.random.default_rng(7)
    servo = ServoModel(SERVO.kp, SERVO.kd, SERVO.torque_limit, SERVO.velocity_limit, rotor_inertia=3e-4)
    damping = SERVO.kd / 2 + DT * SERVO.kp / 4
    joints = np.diag(np.r_[np.zeros(3), np.ones(MODEL.n_joints)])
    zero = np.zeros(MODEL.nv)

    def friction_forces(friction, q, v):
        return dynamics.friction_body_forces(MODEL, friction, dynamics.body_velocities(MODEL, q, v))[0]
    for kind in ('viscous', 'coulomb'):
        friction = FrictionModel.from_surface(SURFACE, kind=kind)
        workspace = ServoStepWorkspace(MODEL, friction, servo, DT)
        for _ in range(20):
            z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev = random_case(rng, MODEL, scale=0.05)
            q, v = generalized_from_absolute(z), generalized_from_absolute(zd)
            w = generalized_from_absolute(1.5 * zd - 0.5 * zd_prev)
            q_half = q + DT / 2 * v
            mass = dynamics.crba(MODEL, q_half) + servo.rotor_inertia * joints
            if friction.is_linear:
                stiffness = np.column_stack([dynamics.rnea(MODEL, q_half, zero, zero,
                                                           friction_forces(friction, q_half, e))
                                             for e in np.eye(MODEL.nv)])
                bias = dynamics.rnea(MODEL, q_half, w, zero)
            else:
                stiffness = np.zeros_like(mass)
                bias = dynamics.rnea(MODEL, q_half, w, zero, friction_forces(friction, q_half, w))
            pd_a = (SERVO.kp * ((q_start + q_ref) / 2 - q[3:] - DT / 4 * v[3:])
                    + SERVO.kd * ((dq_start + dq_ref) / 2 - v[3:] / 2))
            v_new = np.linalg.solve(mass + DT / 2 * stiffness + DT * damping * joints,
                                    (mass - DT / 2 * stiffness) @ v + DT * (np.r_[np.zeros(3), pd_a] - bias))
            q_new = q + DT / 2 * (v + v_new)
            tau_mid = pd_a - damping * v_new[3:]
            dphi_mid = (v[3:] + v_new[3:]) / 2
            assert np.all(np.abs(tau_mid) + SERVO.torque_limit / SERVO.velocity_limit * np.abs(dphi_mid)
                          < SERVO.torque_limit), 'the case must stay on the PD piece'
            tau = SERVO.kp * (q_ref - q_new[3:]) + SERVO.kd * (dq_ref - v_new[3:])
            z_new, zd_new, tau_new = workspace.step(z, zd, q_ref, dq_ref, q_start, dq_start, zd_prev)
            np.testing.assert_allclose(zd_new, absolute_from_generalized(v_new), rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(z_new, absolute_from_generalized(q_new), rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(tau_new, tau, rtol=1e-10, atol=1e-10)


def test_viscous_damping_is_the_friction_force():
    """``viscous_damping`` (the implicit part of the step) is minus the Jacobian of chain.friction_force."""
    rng = np.random.default_rng(3)
    for paper_torque in (False, True):
        friction = FrictionModel.from_surface(SURFACE, paper_torque=paper_torque)
        theta = rng.uniform(-np.pi, np.pi, (4, MODEL.n_links))
        cos, sin = np.cos(theta), np.sin(theta)
        zd = rng.normal(size=(4, MODEL.nv))
        velocities = chain.link_velocities(MODEL, zd, cos, sin)
        force, power = chain.friction_force(MODEL, friction, velocities, cos, sin)
        damping = integrators.viscous_damping(MODEL, friction, cos, sin)
        np.testing.assert_allclose(-np.einsum('bij,bj->bi', damping, zd), force, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.swapaxes(damping, 1, 2), damping, atol=1e-14)
        np.testing.assert_allclose(np.einsum('bi,bij,bj->b', zd, damping, zd), -power, rtol=1e-12)


@pytest.mark.parametrize('gait', [SerpenoidParams(0.7, 0.8, 0.0, 3.0), SerpenoidParams(0.5, 0.8, 0.1, 6.0)],
                         ids=['paper', 'envelope_active'])
def test_servo_rollout_equals_reference_loop(gait, active_set_calls):
    """simulate() steps with the workspace; a loop of the reference servo_step gives the same run."""
    friction = FrictionModel.from_surface(SURFACE)
    duration = 3.0 * 2.0 * np.pi / gait.omega                  # the shortest run simulate() accepts
    trajectory = simulate(MODEL, friction, gait, duration=duration, mode='servo', servo=SERVO,
                          record=True).trajectory
    assert active_set_calls or gait.omega < 5, 'the fast gait must reach the envelope'
    q0 = serpenoid(0.0, gait, MODEL.n_joints)[0]
    headings = np.r_[0.0, np.cumsum(q0)]
    z, zd = np.r_[0.0, 0.0, headings - headings.mean()], np.zeros(MODEL.nv)
    zd_prev, (q_start, dq_start, _) = zd, serpenoid(0.0, gait, MODEL.n_joints)
    steps = 800
    for k in range(1, steps + 1):
        q, dq, _ = serpenoid(k * DT, gait, MODEL.n_joints)
        z, zd_new, tau = reference_step(MODEL, friction, SERVO, z, zd, q, dq, q_start, dq_start, zd_prev)
        zd_prev, zd, q_start, dq_start = zd, zd_new, q, dq
    got = [trajectory[key][steps] for key in ('base_x', 'base_y', 'base_heading')]
    np.testing.assert_allclose(got, z[:3], rtol=0, atol=1e-10)
    np.testing.assert_allclose(trajectory['joint_positions'][steps], np.diff(z[2:]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(trajectory['base_velocity'][steps], zd[:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(trajectory['joint_torques'][steps], tau, rtol=0, atol=1e-9)


def test_step_many_equals_single_steps():
    gait = SerpenoidParams(0.5, 0.8, 0.1, 6.0)
    refs = [serpenoid(k * DT, gait, MODEL.n_joints)[:2] for k in range(1, 101)]
    one, many = SnakeStepper(DESCRIPTION, SURFACE), SnakeStepper(DESCRIPTION, SURFACE)
    for q, dq in refs:
        one.step(q, dq)
    q_block, dq_block = np.array([q for q, _ in refs]), np.array([dq for _, dq in refs])
    many.step_many(q_block[:37], dq_block[:37])
    many.step_many(q_block[37:], dq_block[37:])
    assert many.state.t == pytest.approx(one.state.t)
    for name in ('base_pose', 'joint_positions', 'joint_velocities', 'joint_efforts'):
        np.testing.assert_array_equal(getattr(many.state, name), getattr(one.state, name), err_msg=name)
    with pytest.raises(ValueError, match='q_refs'):
        many.step_many(q_block[:3, :-1], dq_block[:3])
    with pytest.raises(ValueError, match='dq_refs'):
        many.step_many(q_block[:3], dq_block[:2])
    with pytest.raises(ValueError, match='finite'):
        many.step_many(np.full((2, MODEL.n_joints), np.inf), dq_block[:2])
