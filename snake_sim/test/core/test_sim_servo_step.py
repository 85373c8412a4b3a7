"""The single-state servo step (ServoStepWorkspace) against the reference servo_step and crba/rnea."""
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams, serpenoid
from snake_sim.core import SnakeStepper, dynamics, integrators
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
    """A random state and reference; larger scales push joints onto the torque-speed envelope."""
    z = np.concatenate([rng.normal(size=2), rng.uniform(-np.pi, np.pi, model.n_links)])
    zd = scale * rng.normal(size=model.nv)
    q_ref = np.diff(z[2:]) + 0.2 * scale * rng.normal(size=model.n_joints)
    dq_ref = np.diff(zd[2:]) + scale * rng.normal(size=model.n_joints)
    return z, zd, q_ref, dq_ref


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
        expected = servo_step(model, friction, servo, *case, DT)
        before = len(active_set_calls)
        got = workspace.step(*case)
        general += len(active_set_calls) - before
        for name, value, reference in zip(('z', 'zd', 'tau'), got, expected):
            assert value.shape == reference.shape, name
            np.testing.assert_allclose(value, reference, rtol=1e-10, atol=1e-10, err_msg=name)
    assert 0 < general < cases, 'both the PD fast path and the active-set pass must run'


def test_fast_path_equals_crba_rnea_step():
    """The PD step written with the recursive algorithms in generalised coordinates:
    ``(M(q) + dt (kd + dt kp) I_joints) v_new = M v + dt (-rnea(q, v, 0, f_ext) + [0, pd_a])``."""
    rng = np.random.default_rng(7)
    servo = ServoModel(SERVO.kp, SERVO.kd, SERVO.torque_limit, SERVO.velocity_limit, rotor_inertia=3e-4)
    damping = SERVO.kd + DT * SERVO.kp
    for kind in ('viscous', 'coulomb'):
        friction = FrictionModel.from_surface(SURFACE, kind=kind)
        workspace = ServoStepWorkspace(MODEL, friction, servo, DT)
        for _ in range(20):
            z, zd, q_ref, dq_ref = random_case(rng, MODEL, scale=0.05)
            q, v = generalized_from_absolute(z), generalized_from_absolute(zd)
            f_ext, _ = dynamics.friction_body_forces(MODEL, friction, dynamics.body_velocities(MODEL, q, v))
            bias = dynamics.rnea(MODEL, q, v, np.zeros(MODEL.nv), f_ext)
            joints = np.diag(np.r_[np.zeros(3), np.ones(MODEL.n_joints)])
            mass = dynamics.crba(MODEL, q) + servo.rotor_inertia * joints
            pd_a = SERVO.kp * (q_ref - q[3:]) + SERVO.kd * dq_ref
            v_new = np.linalg.solve(mass + DT * damping * joints,
                                    mass @ v + DT * (np.r_[np.zeros(3), pd_a] - bias))
            tau = pd_a - damping * v_new[3:]
            assert np.all(np.abs(tau) + SERVO.torque_limit / SERVO.velocity_limit * np.abs(v_new[3:])
                          < SERVO.torque_limit), 'the case must stay on the PD piece'
            z_new, zd_new, tau_new = workspace.step(z, zd, q_ref, dq_ref)
            zd_expected = absolute_from_generalized(v_new)
            np.testing.assert_allclose(zd_new, zd_expected, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(z_new, z + DT * zd_expected, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(tau_new, tau, rtol=1e-10, atol=1e-10)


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
    steps = 800
    for k in range(1, steps + 1):
        q, dq, _ = serpenoid(k * DT, gait, MODEL.n_joints)
        z, zd, tau = servo_step(MODEL, friction, SERVO, z, zd, q, dq, DT)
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
