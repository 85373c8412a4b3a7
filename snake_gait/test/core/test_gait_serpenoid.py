"""Serpenoid reference (paper Eq. 1-2): closed form, derivatives, properties."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_gait.core import PAPER_EFFICIENT_GAIT, SerpenoidParams, joint_phase_offsets, serpenoid

finite = dict(allow_nan=False, allow_infinity=False)


def test_closed_form_values():
    p = SerpenoidParams(alpha=0.3, beta=0.5, gamma=0.1, omega=2.0)
    t = 0.7
    q, dq, ddq = serpenoid(np.array([t]), p, n_joints=8)
    for i in range(1, 9):   # the paper's joint index starts at 1 (tail)
        arg = p.omega * t + (i - 1) * p.beta
        assert q[0, i - 1] == pytest.approx(2 * p.alpha * math.sin(arg) + p.gamma)
        assert dq[0, i - 1] == pytest.approx(2 * p.alpha * p.omega * math.cos(arg))
        assert ddq[0, i - 1] == pytest.approx(-2 * p.alpha * p.omega ** 2 * math.sin(arg))


def test_derivatives_match_finite_differences():
    t = np.linspace(0.0, 3.0, 3001)
    q, dq, ddq = serpenoid(t, PAPER_EFFICIENT_GAIT, n_joints=8)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(q, h, axis=0)[1:-1], dq[1:-1], atol=2e-5)
    np.testing.assert_allclose(np.gradient(dq, h, axis=0)[1:-1], ddq[1:-1], atol=1e-4)


def test_eq2_abc_form():
    p = SerpenoidParams.from_abc(a=1.2, b=6.4, c=0.8, n_links=9, omega=1.0)
    assert p.beta == pytest.approx(6.4 / 9)
    assert p.alpha == pytest.approx(1.2 * abs(math.sin(p.beta / 2)))
    assert p.gamma == pytest.approx(-0.8 / 9)
    with pytest.raises(ValueError, match='n_links'):
        SerpenoidParams.from_abc(1, 1, 0, n_links=1)


@pytest.mark.parametrize('kwargs, message', [
    (dict(alpha=math.nan, beta=0.5), 'alpha must be a finite'),
    (dict(alpha=0.5, beta=math.inf), 'beta must be a finite'),
    (dict(alpha=-0.1, beta=0.5), 'alpha must be >= 0'),
])
def test_invalid_parameters_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SerpenoidParams(**kwargs)


def test_wave_travels_from_head_to_tail():
    """With beta, omega > 0 the joint i+1 (headward) leads joint i by beta.

    A crest that is at joint i at time t is at joint i-1 (tailward) at
    t + beta/omega: the body wave runs head -> tail, which pushes the snake
    toward the head (checked in the simulator tests).
    """
    p = SerpenoidParams(alpha=0.4, beta=0.6, gamma=0.0, omega=2.0)
    t = np.array([1.0, 1.0 + p.beta / p.omega])
    q, _, _ = serpenoid(t, p, n_joints=8)
    np.testing.assert_allclose(q[1, :-1], q[0, 1:], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(alpha=st.floats(0, 1.0, **finite), beta=st.floats(-math.pi, math.pi, **finite),
       gamma=st.floats(-0.5, 0.5, **finite), omega=st.floats(-4, 4, **finite),
       t=st.floats(0, 1e3, **finite))
def test_bounds(alpha, beta, gamma, omega, t):
    p = SerpenoidParams(alpha=alpha, beta=beta, gamma=gamma, omega=omega)
    q, dq, _ = serpenoid(np.array([t]), p, n_joints=8)
    assert np.all(np.abs(q - gamma) <= 2 * alpha + 1e-12)
    assert np.all(np.abs(dq) <= p.peak_joint_velocity() + 1e-12)


def test_phase_offsets_start_at_zero():
    np.testing.assert_allclose(joint_phase_offsets(4, 0.5), [0.0, 0.5, 1.0, 1.5])
