"""Ground friction: never injects energy, integrates correctly along the link (Eq. 9-13)."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_sim.core import chain
from snake_sim.core.friction import FrictionModel
from snake_sim.core.model import SnakeModel

MODEL = SnakeModel(9, 0.1, 0.4, 4.1667e-4)
speeds = st.floats(-5.0, 5.0, allow_nan=False)
coefficients = st.floats(0.0, 50.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(v_t=speeds, v_n=speeds, omega=st.floats(-50.0, 50.0, allow_nan=False), c_t=coefficients,
       c_n=coefficients,
       kind=st.sampled_from(['viscous', 'coulomb']), paper_torque=st.booleans())
def test_friction_power_is_never_positive(v_t, v_n, omega, c_t, c_n, kind, paper_torque):
    friction = FrictionModel(c_t=c_t, c_n=c_n, mu_t=c_t / 50.0, mu_n=c_n / 50.0, kind=kind,
                             paper_torque=paper_torque)
    f_t, f_n, tau, power = friction.link_forces(MODEL, np.array([v_t]), np.array([v_n]), np.array([omega]))
    assert power[0] <= 0.0
    if kind == 'viscous':   # power of the resultant equals the integrated power
        assert np.isclose(power[0], f_t[0] * v_t + f_n[0] * v_n + tau[0] * omega, rtol=1e-12, atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(state=st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=2 * MODEL.nq, max_size=2 * MODEL.nq),
       kind=st.sampled_from(['viscous', 'coulomb']))
def test_whole_body_friction_power_is_never_positive(state, kind):
    friction = FrictionModel(c_t=1.0, c_n=10.0, mu_t=0.1, mu_n=1.0, kind=kind)
    z, zd = np.array(state[:MODEL.nq]), np.array(state[MODEL.nq:])
    cos, sin = np.cos(z[2:]), np.sin(z[2:])
    force, power = chain.friction_force(MODEL, friction, chain.link_velocities(MODEL, zd, cos, sin), cos, sin)
    assert power <= 0.0
    assert np.isclose(force @ zd, power)


def test_viscous_resultant_equals_integral_along_the_link():
    """Eq. 9 integrated numerically over [-L/2, L/2] gives Eq. 11 and the L^2/12 torque of Eq. 13."""
    friction = FrictionModel(c_t=1.0, c_n=10.0)
    v_t, v_n, omega = 0.3, -0.2, 1.7
    L, m = MODEL.link_length, MODEL.link_mass
    s = np.linspace(-L / 2, L / 2, 200001)
    dm = m / L
    df_n = -friction.c_n * (v_n + s * omega) * dm
    f_t, f_n, tau, _ = friction.link_forces(MODEL, np.array(v_t), np.array(v_n), np.array(omega))
    assert np.isclose(f_t, -friction.c_t * v_t * m)
    assert np.isclose(f_n, np.trapezoid(df_n, s), rtol=1e-9)
    assert np.isclose(tau, np.trapezoid(s * df_n, s), rtol=1e-6)
    assert np.isclose(tau, -friction.c_n * m * L ** 2 / 12 * omega)
    paper = FrictionModel(c_t=1.0, c_n=10.0, paper_torque=True)
    assert np.isclose(paper.link_forces(MODEL, np.array(v_t), np.array(v_n), np.array(omega))[2],
                      -friction.c_n * m * L ** 2 / 3 * omega)


def test_world_frame_matrix_is_the_corrected_eq_11():
    """f = -m [[c^2 C_T + s^2 C_N, s c (C_T - C_N)], [., s^2 C_T + c^2 C_N]] V.

    The paper prints c^2 C_T - s^2 C_N in the first entry."""
    friction = FrictionModel(c_t=1.0, c_n=10.0)
    model = SnakeModel(2, 0.1, 0.4, 4.1667e-4)
    theta = 0.6
    c, s = np.cos(theta), np.sin(theta)
    zd = np.array([0.3, -0.4, 0.0, 0.0])               # pure translation, both links at theta
    z = np.array([0.0, 0.0, theta, theta])
    force, _ = chain.friction_force(model, friction, chain.link_velocities(model, zd, np.cos(z[2:]),
                                                                           np.sin(z[2:])),
                                    np.cos(z[2:]), np.sin(z[2:]))
    matrix = np.array([[c * c * 1.0 + s * s * 10.0, s * c * (1.0 - 10.0)],
                       [s * c * (1.0 - 10.0), s * s * 1.0 + c * c * 10.0]])
    np.testing.assert_allclose(force[:2], -model.total_mass * matrix @ zd[:2], atol=1e-12)


def test_coulomb_saturates_at_mu_times_load():
    friction = FrictionModel(c_t=1.0, c_n=10.0, mu_t=0.2, mu_n=0.8, kind='coulomb', v_reg=1e-4)
    weight = MODEL.link_mass * MODEL.gravity
    f_t, f_n, tau, _ = friction.link_forces(MODEL, np.array([2.0, 0.0]), np.array([0.0, -2.0]), np.zeros(2))
    np.testing.assert_allclose(f_t, [-0.2 * weight, 0.0], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(f_n, [0.0, 0.8 * weight], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
