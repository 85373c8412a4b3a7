"""GaitGenerator: phase continuity, bounded slew, ramps, limits; steering; settings."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_gait.core import GaitGenerator, GaitState, LinearSteering, SerpenoidParams, serpenoid
from snake_gait.core.settings import GaitSettings

DT = 0.01
LIMIT = 1.5708


def make_generator(params, ramp_time=1.0, amplitude_rate=0.5, omega_rate=2.0):
    return GaitGenerator(8, params, position_limit=LIMIT, amplitude_rate=amplitude_rate,
                         omega_rate=omega_rate, ramp_time=ramp_time)


def run(generator, seconds):
    """First-point references every DT for ``seconds``; shape (steps, joints)."""
    rows = []
    for _ in range(int(round(seconds / DT))):
        generator.step(DT)
        rows.append(generator.sample([0.0]).q[0])
    return np.array(rows)


def test_starts_straight_and_ramps_to_the_closed_form():
    p = SerpenoidParams(alpha=0.5, beta=0.7, gamma=0.0, omega=2.0)
    gen = make_generator(p, ramp_time=1.0)
    assert np.allclose(gen.sample([0.0]).q, 0.0)
    gen.enable(True)
    assert gen.state is GaitState.STARTING
    run(gen, 1.0)
    assert gen.state is GaitState.RUNNING and gen.envelope == pytest.approx(1.0)
    # Past the ramp the reference is the serpenoid at the integrated phase.
    sample = gen.sample([0.0, 0.05])
    expected, _, _ = serpenoid(np.array([0.0, 0.05]) + gen.phase / p.omega, p, 8)
    np.testing.assert_allclose(sample.q, expected, atol=1e-12)


def test_stop_ramps_back_to_straight():
    gen = make_generator(SerpenoidParams(0.5, 0.7, 0.1, 2.0), ramp_time=0.5)
    gen.enable(True)
    run(gen, 1.0)
    gen.enable(False)
    assert gen.state is GaitState.STOPPING
    run(gen, 0.5)
    assert gen.state is GaitState.STOPPED
    np.testing.assert_allclose(gen.sample([0.0, 0.1]).q, 0.0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(new_alpha=st.floats(0.0, 0.7), new_beta=st.floats(-1.5, 1.5),
       new_gamma=st.floats(-0.15, 0.15), new_omega=st.floats(-4.0, 4.0))
def test_parameter_changes_never_jump(new_alpha, new_beta, new_gamma, new_omega):
    """Any change keeps |q(t+DT) - q(t)| within what the slew limits allow."""
    old = SerpenoidParams(alpha=0.5, beta=0.8, gamma=0.0, omega=3.0)
    gen = make_generator(old, ramp_time=0.2)
    gen.enable(True)
    before = run(gen, 0.5)
    gen.set_target(SerpenoidParams(new_alpha, new_beta, new_gamma, new_omega))
    after = run(gen, 1.5)
    steps = np.abs(np.diff(np.vstack([before[-1:], after]), axis=0))
    # Per step: 2*alpha*|omega|*DT from the wave, plus the slew of alpha (x2),
    # gamma, and beta (shifts joint i by up to (i-1)*rate*DT*2*alpha).
    bound = (2 * 0.7 * 4.0 + 0.5 * (2 + 1 + 7 * 2 * 0.7)) * DT
    assert steps.max() <= bound * 1.05


def test_omega_change_keeps_phase_continuous():
    """Recomputing omega*t would jump by t*delta_omega; integrating does not."""
    gen = make_generator(SerpenoidParams(0.5, 0.8, 0.0, 3.0), ramp_time=0.1, omega_rate=1e6)
    gen.enable(True)
    run(gen, 10.0)       # omega*t = 30 rad here; a jump would be obvious
    gen.set_target(SerpenoidParams(0.5, 0.8, 0.0, 1.0))
    for _ in range(100):             # the slew, smoothed, lasts 2*SLEW_SMOOTHING_S
        phase, omega = gen.phase, gen.current.omega
        gen.step(DT)
        # The exact integral of a monotonic omega over the step (to rounding: the
        # raw slew of 1e6 rad/s^2 cancels in sums of ~1e4).
        assert omega * DT + 1e-9 >= gen.phase - phase >= gen.current.omega * DT - 1e-9
    assert gen.current.omega == 1.0
    phase = gen.phase
    gen.step(DT)
    assert gen.phase - phase == pytest.approx(1.0 * DT)


def test_clamping_is_reported():
    gen = make_generator(SerpenoidParams(alpha=0.75, beta=0.8, gamma=0.3, omega=2.0),
                         ramp_time=0.1)
    gen.enable(True)
    run(gen, 0.2)
    times = np.linspace(0.0, math.pi, 50)
    sample = gen.sample(times)
    assert sample.clamped
    assert np.abs(sample.q).max() <= LIMIT


def test_linear_steering_maps_cmd_vel_to_omega_and_gamma():
    steering = LinearSteering(speed_per_omega=0.02, yaw_rate_per_gamma=1.0, max_omega=4.0,
                              max_gamma=0.5)
    omega, gamma, saturated = steering.command(0.04, 0.2)
    assert (omega, gamma, saturated) == (pytest.approx(2.0), pytest.approx(0.1), False)
    omega, _, saturated = steering.command(1.0, 0.0)
    assert omega == 4.0 and saturated
    with pytest.raises(ValueError, match='non-finite'):
        steering.command(math.nan, 0.0)


BASE = dict(shape_mode='alpha_beta_gamma', alpha=0.5, beta=0.8, gamma=0.0, omega=3.0,
            a=1.0, b=7.2, c=0.0, rate_hz=50.0, horizon_s=0.2, horizon_points=11,
            ramp_time_s=2.0, amplitude_rate=0.5, omega_rate=2.0, cmd_vel_timeout_s=0.5,
            autostart=True)
LIMITS = dict(n_links=9, position_limit=LIMIT, max_omega=4.0)


@pytest.mark.parametrize('change, reason', [
    (dict(alpha=math.nan), 'alpha must be finite'),
    (dict(omega=9.0), 'omega = 9 is outside'),
    (dict(alpha=0.8), r'2\*alpha \+ \|gamma\|'),
    (dict(rate_hz=0.0), 'rate_hz'),
    (dict(horizon_points=1), 'horizon_points'),
    (dict(horizon_points=101), r'what the bridge and the sim accept'),
    (dict(shape_mode='fast'), 'shape_mode'),
    (dict(alpha=-0.1), 'alpha must be >= 0'),
])
def test_settings_reject_with_reason(change, reason):
    with pytest.raises(ValueError, match=reason):
        GaitSettings.from_mapping({**BASE, **change}, **LIMITS)


def test_settings_abc_mode_uses_eq2():
    settings_ = GaitSettings.from_mapping({**BASE, 'shape_mode': 'abc'}, **LIMITS)
    expected = SerpenoidParams.from_abc(1.0, 7.2, 0.0, 9, 3.0)
    assert dataclasses.astuple(settings_.serpenoid(9)) == pytest.approx(
        dataclasses.astuple(expected))


@pytest.mark.parametrize('change', [dict(beta=1.3), dict(beta=0.3, alpha=0.6),
                                    dict(alpha=0.5, beta=1.2, gamma=0.1, omega=3.5)])
def test_shape_slews_keep_the_velocity_references_inside_the_velocity_limit(change):
    """A beta slew adds 2 alpha (i-1) beta' to joint i's velocity: at the full
    amplitude_rate the head joint would exceed the servo's 6 rad/s; the generator
    slows the slew instead (and the derivatives stay exact: the sampled dq is the
    numerical derivative of the sampled q)."""
    start = SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=3.0)    # 2 alpha omega 4.2

    def peak_velocity(velocity_limit):
        gen = GaitGenerator(8, start, position_limit=LIMIT, amplitude_rate=0.5,
                            omega_rate=2.0, ramp_time=1.0, velocity_limit=velocity_limit)
        gen.enable(True)
        run(gen, 1.5)
        gen.set_target(dataclasses.replace(start, **change))
        times = np.arange(0.0, 8.0, 1e-3)
        sample = gen.sample(times)
        np.testing.assert_allclose(np.gradient(sample.q, times, axis=0)[1:-1],
                                   sample.dq[1:-1], atol=2e-3)
        run(gen, 8.0)                                    # slower, but it arrives
        assert gen.current == dataclasses.replace(start, **change)
        return float(np.abs(sample.dq).max())

    assert peak_velocity(math.inf) > 6.0 or change == dict(beta=0.3, alpha=0.6)
    assert peak_velocity(6.0) <= 6.0 + 1e-9
