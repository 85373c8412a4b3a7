"""SnakeStepper, the sim node's API: state contents, agreement with the rollout, symmetry, hold."""
import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core import SerpenoidParams, serpenoid
from snake_sim.core import SnakeState, SnakeStepper, integrators
from snake_sim.core.friction import FrictionModel
from snake_sim.core.kinematic import relative_headings
from snake_sim.core.model import SnakeModel
from snake_sim.core.rollout import simulate
from snake_sim.core.servo import ServoModel

DESCRIPTION = load_description()
SURFACE = DESCRIPTION.surface()
GAIT = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.1, omega=6.0)
N_JOINTS = DESCRIPTION.n_joints


def run(stepper, params, steps, sign=1.0):
    for k in range(1, steps + 1):
        q, dq, _ = serpenoid(k * stepper.dt, params, N_JOINTS)
        stepper.step(sign * q, sign * dq)
    return stepper.state


def start_heading(params):
    return float(-relative_headings(serpenoid(0.0, params, N_JOINTS)[0]).mean())


def test_state_fields_and_units():
    stepper = SnakeStepper(DESCRIPTION, SURFACE)
    state = stepper.state
    assert isinstance(state, SnakeState) and state.t == 0.0 and state.kinetic_energy == 0.0
    state = run(stepper, GAIT, 500)
    n = DESCRIPTION.n_links
    assert np.isclose(state.t, 0.5)
    for name, shape in (('joint_positions', (n - 1,)), ('joint_velocities', (n - 1,)),
                        ('joint_efforts', (n - 1,)),
                        ('base_pose', (3,)), ('com_position', (2,)), ('com_velocity', (2,)),
                        ('link_poses', (n, 3))):
        value = getattr(state, name)
        assert value.shape == shape, name
        with pytest.raises(ValueError):
            value[0] = 1.0                                # read-only snapshot
    assert np.all(np.abs(state.joint_efforts) <= DESCRIPTION.limits.torque + 1e-9)
    assert state.power_loss > 0 and state.kinetic_energy > 0
    assert np.isclose(state.power_in, state.joint_efforts @ state.joint_velocities)
    np.testing.assert_allclose(state.com_position, state.link_poses[:, :2].mean(axis=0))
    assert np.isclose(state.heading, state.link_poses[:, 2].mean())
    # Link 1's CM is half a link ahead of the tail tip (base_pose).
    x, y, theta = state.base_pose
    half = DESCRIPTION.link.length / 2
    np.testing.assert_allclose(state.link_poses[0],
                               [x + half * np.cos(theta), y + half * np.sin(theta), theta])
    np.testing.assert_allclose(state.joint_positions, np.diff(state.link_poses[:, 2]))


def test_stepper_reproduces_the_servo_rollout():
    rollout = simulate(SnakeModel.from_description(DESCRIPTION), FrictionModel.from_surface(SURFACE), GAIT,
                       duration=3.2, mode='servo', servo=ServoModel.from_description(DESCRIPTION),
                       record=True)
    traj = rollout.trajectory
    stepper = SnakeStepper(DESCRIPTION, SURFACE)
    q0, dq0, _ = serpenoid(0.0, GAIT, N_JOINTS)
    stepper.reset(joint_positions=q0, base_pose=(0.0, 0.0, start_heading(GAIT)), reference=(q0, dq0))
    state = run(stepper, GAIT, 1000)
    np.testing.assert_allclose(state.base_pose, [traj['base_x'][1000], traj['base_y'][1000],
                                                 traj['base_heading'][1000]], atol=1e-10)
    np.testing.assert_allclose(state.joint_efforts, traj['joint_torques'][1000], atol=1e-9)
    np.testing.assert_allclose(state.com_velocity, [traj['com_vx'][1000], traj['com_vy'][1000]], atol=1e-10)


def test_step_starts_from_the_previous_reference():
    """The servo law is the trapezoid over the step: a step starts from the previous step's
    reference; the first step after reset from its own (or from ``reset(reference=...)``)."""
    model = SnakeModel.from_description(DESCRIPTION)
    workspace = integrators.ServoStepWorkspace(model, FrictionModel.from_surface(SURFACE),
                                               ServoModel.from_description(DESCRIPTION), 1e-3)
    (q1, dq1, _), (q2, dq2, _) = serpenoid(1e-3, GAIT, N_JOINTS), serpenoid(2e-3, GAIT, N_JOINTS)
    stepper = SnakeStepper(DESCRIPTION, SURFACE)
    stepper.step(q1, dq1)
    stepper.step(q2, dq2)
    z0 = np.zeros(model.nq)
    rest = np.zeros(model.nv)
    z1, zd1, _ = workspace.step(z0, rest, q1, dq1, q1, dq1, rest)
    z2, zd2, tau2 = workspace.step(z1, zd1, q2, dq2, q1, dq1, rest)
    np.testing.assert_array_equal(stepper.state.base_pose, z2[:3])
    np.testing.assert_array_equal(stepper.state.joint_efforts, tau2)
    start = (0.5 * q1, 0.5 * dq1)
    stepper.reset(reference=start)
    stepper.step(q1, dq1)
    expected = workspace.step(z0, rest, q1, dq1, *start, rest)[0]
    np.testing.assert_array_equal(stepper.state.base_pose, expected[:3])


def test_mirrored_reference_mirrors_the_path():
    """phi -> -phi (and the start pose mirrored) gives y -> -y, heading -> -heading exactly."""
    q0 = serpenoid(0.0, GAIT, N_JOINTS)[0]
    left, right = SnakeStepper(DESCRIPTION, SURFACE), SnakeStepper(DESCRIPTION, SURFACE)
    left.reset(joint_positions=q0, base_pose=(0.0, 0.0, start_heading(GAIT)))
    right.reset(joint_positions=-q0, base_pose=(0.0, 0.0, -start_heading(GAIT)))
    a, b = run(left, GAIT, 800), run(right, GAIT, 800, sign=-1.0)
    np.testing.assert_allclose(b.link_poses * [1, -1, -1], a.link_poses, atol=1e-10)
    assert abs(a.com_position[1]) > 1e-3


def test_hold_keeps_the_pose_and_comes_to_rest():
    stepper = SnakeStepper(DESCRIPTION, SURFACE)
    run(stepper, GAIT, 300)
    pose = stepper.state.joint_positions.copy()
    speed = np.linalg.norm(stepper.state.com_velocity)
    for _ in range(1000):
        stepper.hold()
    state = stepper.state
    np.testing.assert_allclose(state.joint_positions, pose, atol=2e-3)
    assert np.abs(state.joint_velocities).max() < 1e-2
    assert np.linalg.norm(state.com_velocity) < 0.02 * speed      # glides to rest (C_T = 1/s)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match='dt'):
        SnakeStepper(DESCRIPTION, SURFACE, dt=0.0)
    with pytest.raises(ValueError, match='friction'):
        SnakeStepper(DESCRIPTION, SURFACE, friction='sticky')
    stepper = SnakeStepper(DESCRIPTION, SURFACE, friction='coulomb', paper_torque=True)
    with pytest.raises(ValueError, match='q_ref'):
        stepper.step(np.zeros(N_JOINTS + 1), np.zeros(N_JOINTS))
    with pytest.raises(ValueError, match='finite'):
        stepper.step(np.full(N_JOINTS, np.nan), np.zeros(N_JOINTS))
    with pytest.raises(ValueError, match='base_pose'):
        stepper.reset(base_pose=(0.0, 0.0))
    stepper.step(np.full(N_JOINTS, 0.2), np.zeros(N_JOINTS))
    assert stepper.state.t == pytest.approx(1e-3)


def test_a_ground_changed_mid_run_takes_over_from_the_next_step_with_energy_balanced():
    new_ground = DESCRIPTION.surface('low_ratio')
    changed, kept = SnakeStepper(DESCRIPTION, SURFACE), SnakeStepper(DESCRIPTION, SURFACE)
    for stepper in (changed, kept):
        run(stepper, GAIT, 500)
    changed.set_ground(new_ground)
    assert (changed.friction.c_t, changed.friction.c_n) == (new_ground.c_t, new_ground.c_n)
    assert changed.friction.kind == kept.friction.kind
    np.testing.assert_array_equal(changed.state.base_pose, kept.state.base_pose)  # same state
    kinetic, work, loss = changed.state.kinetic_energy, 0.0, 0.0
    for k in range(501, 1501):
        q, dq, _ = serpenoid(k * changed.dt, GAIT, N_JOINTS)
        for stepper in (changed, kept):
            stepper.step(q, dq)
        work += changed.state.power_in * changed.dt
        loss += changed.state.power_loss * changed.dt
    # The other ground moves the body otherwise; the energy still balances on it.
    assert np.linalg.norm(changed.state.base_pose[:2] - kept.state.base_pose[:2]) > 1e-3
    assert work == pytest.approx(loss + changed.state.kinetic_energy - kinetic, rel=5e-3)
