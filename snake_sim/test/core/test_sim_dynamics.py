"""Recursive algorithms against Pinocchio and each other; closed-form terms against them."""
import numpy as np
import pytest

from snake_sim.core import chain, dynamics, kinematic
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import (
    SnakeModel,
    absolute_from_generalized,
    generalized_force_from_absolute,
    generalized_from_absolute,
)
from snake_sim.core.pinocchio_chain import pinocchio_chain
from snake_sim.core.spatial import crf, crm, plnr, to_pinocchio

MODELS = [SnakeModel(2, 0.12, 0.3, 5e-4), SnakeModel(5, 0.1, 0.4, 4.1667e-4),
          SnakeModel(9, 0.1, 0.4, 4.1667e-4)]


def random_state(model, rng, scale=1.0):
    return (rng.uniform(-np.pi, np.pi, model.nq), scale * rng.normal(size=model.nv),
            scale * rng.normal(size=model.nv))


@pytest.mark.parametrize('model', MODELS, ids=lambda m: f'n{m.n_links}')
def test_rnea_crba_aba_match_pinocchio(model):
    pin, pm, data = pinocchio_chain(model)
    rng = np.random.default_rng(model.n_links)
    for _ in range(10):
        q, v, a = random_state(model, rng, scale=3.0)
        f_ext = rng.normal(size=(model.nv, 3))
        pin_fext = [pin.Force.Zero()] + [pin.Force(to_pinocchio(f)) for f in f_ext]
        tau_pin = pin.rnea(pm, data, q, v, a, pin_fext)
        np.testing.assert_allclose(dynamics.rnea(model, q, v, a, f_ext), tau_pin, rtol=0, atol=1e-9)
        mass_pin = pin.crba(pm, data, q)
        mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
        np.testing.assert_allclose(dynamics.crba(model, q), mass_pin, rtol=0, atol=1e-9)
        np.testing.assert_allclose(dynamics.aba(model, q, v, tau_pin, f_ext), a, rtol=0, atol=1e-8)


@pytest.mark.parametrize('model', MODELS, ids=lambda m: f'n{m.n_links}')
def test_mass_matrix_symmetric_positive_definite_and_consistent(model):
    rng = np.random.default_rng(1)
    q, v, a = (np.array(x) for x in zip(*(random_state(model, rng) for _ in range(16))))
    mass = dynamics.crba(model, q)                                   # batched (16, nv, nv)
    np.testing.assert_array_equal(mass, np.swapaxes(mass, -1, -2))
    assert np.all(np.linalg.eigvalsh(mass) > 0)
    bias = dynamics.rnea(model, q, v, np.zeros_like(a))
    tau = dynamics.rnea(model, q, v, a)
    np.testing.assert_allclose(tau, np.einsum('bij,bj->bi', mass, a) + bias, atol=1e-12)
    np.testing.assert_allclose(dynamics.forward_dynamics(model, q, v, tau), a, atol=1e-10)
    np.testing.assert_allclose(dynamics.aba(model, q, v, tau), a, atol=1e-10)
    # A batched call equals the single ones.
    np.testing.assert_allclose(tau[3], dynamics.rnea(model, q[3], v[3], a[3]), atol=1e-15)


def test_spatial_operators():
    rng = np.random.default_rng(2)
    v, w = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(crm(v) @ v, 0.0, atol=1e-15)
    # Power invariance: (v x* f) . w = -f . (v x w).
    f = rng.normal(size=3)
    assert np.isclose((crf(v) @ f) @ w, -(f @ (crm(v) @ w)))
    x = plnr(0.7, (0.3, -0.2))
    np.testing.assert_allclose(np.linalg.inv(x), plnr(-0.7, -np.array([[np.cos(0.7), -np.sin(0.7)],
                                                                        [np.sin(0.7), np.cos(0.7)]]).T
                                                      @ np.array([0.3, -0.2])), atol=1e-12)


@pytest.mark.parametrize('model', MODELS[1:], ids=lambda m: f'n{m.n_links}')
@pytest.mark.parametrize('kind', ['viscous', 'coulomb'])
def test_closed_form_terms_match_recursive(model, kind):
    friction = FrictionModel(c_t=1.0, c_n=10.0, mu_t=0.1, mu_n=1.0, kind=kind)
    rng = np.random.default_rng(3)
    q, v, a = random_state(model, rng)
    z, zd, zdd = (absolute_from_generalized(x) for x in (q, v, a))
    np.testing.assert_allclose(generalized_from_absolute(z), q, atol=1e-15)
    cos, sin = np.cos(z[2:]), np.sin(z[2:])
    vel = chain.link_velocities(model, zd, cos, sin)
    friction_q, power = chain.friction_force(model, friction, vel, cos, sin)
    f_ext, power_rnea = dynamics.friction_body_forces(model, friction, dynamics.body_velocities(model, q, v))
    residual_z = (chain.mass_times(model, cos, sin, zdd) + chain.bias_force(model, cos, sin, zd[2:])
                  - friction_q)
    np.testing.assert_allclose(generalized_force_from_absolute(residual_z),
                               dynamics.rnea(model, q, v, a, f_ext), atol=1e-10)
    np.testing.assert_allclose(chain.mass_matrix(model, cos, sin) @ zdd,
                               chain.mass_times(model, cos, sin, zdd),
                               atol=1e-12)
    assert np.isclose(power, power_rnea)
    assert np.isclose(power, generalized_force_from_absolute(friction_q) @ v)      # virtual power
    mass = dynamics.crba(model, q)
    assert np.isclose(chain.kinetic_energy(model, vel), 0.5 * v @ mass @ v)


@pytest.mark.parametrize('paper_torque', [False, True])
def test_shape_terms_match_chain(paper_torque):
    """Locked inertia, shape momentum and the viscous base friction of the kinematic mode."""
    model = MODELS[2]
    friction = FrictionModel(c_t=1.5, c_n=8.0, paper_torque=paper_torque)
    rng = np.random.default_rng(4)
    psi = kinematic.relative_headings(rng.uniform(-1, 1, model.n_joints))
    dpsi = kinematic.relative_headings(rng.normal(size=model.n_joints))
    terms = kinematic.shape_terms(model, friction, psi, dpsi)
    xi = rng.normal(size=3)
    h = np.linalg.solve(terms.velocity_gain, xi - terms.velocity_offset)
    zd = kinematic.base_expand(xi, dpsi)
    cos, sin = np.cos(psi), np.sin(psi)
    np.testing.assert_allclose(h, kinematic.base_reduce(chain.mass_matrix(model, cos, sin) @ zd), atol=1e-12)
    vel = chain.link_velocities(model, zd, cos, sin)
    force, _ = chain.friction_force(model, friction, vel, cos, sin)
    np.testing.assert_allclose(terms.friction_offset + terms.friction_gain @ h, kinematic.base_reduce(force),
                               atol=1e-12)
    dry = FrictionModel(c_t=1.0, c_n=1.0, mu_t=0.1, mu_n=1.0, kind='coulomb')
    coulomb = kinematic.shape_terms(model, dry, psi, dpsi)
    link = coulomb.link_velocity_offset + coulomb.link_velocity_gain @ xi
    np.testing.assert_allclose(link, np.concatenate([vel.v_t, vel.v_n, vel.omega]), atol=1e-12)
    np.testing.assert_allclose(coulomb.velocity_gain, terms.velocity_gain, atol=1e-12)
