"""GaitGenerator: published q, dq, ddq are exact time derivatives of each other.

The generator is stepped at h and its first points are differentiated by
central differences, C(f) = (f(t+h) - f(t-h))/(2h). With |q'''| <= M near t,
|C(q) - q'| <= h^2/6 * M. ddq is continuous but q''' jumps where a raw slew
turns (see snake_gait.core.ramps), so for the accelerations the bound is
|C(dq) - dq'| <= h/4 * osc, osc the oscillation of q''' over [t-h, t+h]
(h^2/6 * |q''''| where smooth; the test adds the two, as a turn can oppose the
trend of q''' and hide from a difference of third differences). M and osc come from the positions alone (third
differences over the samples around t, times 2 for the variation inside a
window), never from the derivatives under test. Every kind of change is covered: the start and
stop ramps (and reversing one half way), alpha, beta, gamma and omega slews,
a new target in the middle of a slew, a rate limit changed during a slew.

The horizon checks: ``sample(times)`` is what the generator will be after
stepping by ``times``, with any step sizes.
"""
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from snake_gait.core import GaitGenerator, SerpenoidParams
from snake_gait.core.ramps import SLEW_SMOOTHING_S

N_JOINTS = 8
LIMIT = 1.5708
FLOOR = 1e-6   # rad/s: rounding and near-zero noise, 1e-4 of the smallest missing term


def make_generator(params, ramp_time=0.6, amplitude_rate=0.5, omega_rate=2.0):
    return GaitGenerator(N_JOINTS, params, position_limit=LIMIT, amplitude_rate=amplitude_rate,
                         omega_rate=omega_rate, ramp_time=ramp_time)


def run(generator, h, seconds, events=()):
    """First points every h for ``seconds``: (q, dq, ddq), each (steps + 1, n).

    events: (time s, callable(generator)), applied at the first step at or
    after their time, as the node applies a parameter between two ticks.
    """
    pending = sorted(events, key=lambda e: e[0])
    rows = []
    for k in range(int(round(seconds / h)) + 1):
        while pending and pending[0][0] <= k * h + 1e-12:
            pending.pop(0)[1](generator)
        sample = generator.sample([0.0])
        rows.append((sample.q[0], sample.dq[0], sample.ddq[0]))
        generator.step(h)
    return tuple(np.array([r[i] for r in rows]) for i in range(3))


def third_differences(f, h):
    """Third differences / h^3 of f (K, n); row j spans samples j .. j+3."""
    return np.diff(f, n=3, axis=0) / h ** 3


def windows_around(count, size, reach):
    """Row indices (reach, K-2) of the windows within samples k-reach .. k+reach."""
    k = np.arange(1, count - 1)
    return [np.clip(k - shift, 0, size - 1) for shift in range(reach, 3 - reach - 1, -1)]


def derivative_check(q, dq, ddq, h):
    """(velocity error, its tolerance, acceleration error, its tolerance) at samples 1..K-2."""
    d3 = third_differences(q, h)
    wider = np.array([d3[w] for w in windows_around(len(q), len(d3), 3)])   # within k-3..k+3
    v_error = np.abs(dq[1:-1] - (q[2:] - q[:-2]) / (2 * h))
    a_error = np.abs(ddq[1:-1] - (dq[2:] - dq[:-2]) / (2 * h))
    # h^2/6 max|q'''| bounds the central difference's error; the third differences
    # average q''' over four samples, so where q''' jumps (a slew or ramp starts) the
    # ones next to the sample miss its one-sided maximum: the window k-3..k+3 (as for
    # the acceleration) and a margin of 3 (k-2..k+2 with 2 failed by 2-3 % at slew
    # starts, the @examples below) still leave the bound ~1e5 below a missing term.
    v_tol = h * h / 6.0 * 3.0 * np.abs(wider).max(axis=0) + FLOOR
    d4 = np.diff(d3, axis=0) / h                                            # fourth differences
    d4_near = np.array([d4[w] for w in windows_around(len(q), len(d4), 3)[:-1]])
    # Where raw slopes turn (q''' jumps) the central difference of dq is only O(h): h times
    # the jump seen within k-3..k+3 bounds it, also where two turns fall in one window
    # (h/4 per turn, and up to four turns: a change, a stop and both ends of a ramp).
    a_tol = (h * (wider.max(axis=0) - wider.min(axis=0))
             + h * h / 6.0 * 2.0 * np.abs(d4_near).max(axis=0) + FLOOR / h)
    return v_error, v_tol, a_error, a_tol


def assert_exact_derivatives(q, dq, ddq, h):
    v_error, v_tol, a_error, a_tol = derivative_check(q, dq, ddq, h)
    report = (f'velocity error max {v_error.max():.3g} rad/s (worst ratio to tolerance '
              f'{(v_error / v_tol).max():.3g}), acceleration error max {a_error.max():.3g} '
              f'rad/s^2 (ratio {(a_error / a_tol).max():.3g})')
    assert np.all(v_error <= v_tol), report
    assert np.all(a_error <= a_tol), report
    return report


PAPER = SerpenoidParams(alpha=0.6, beta=0.8, gamma=0.05, omega=3.0)
H = 2e-3


def on(generator):
    generator.enable(True)


def off(generator):
    generator.enable(False)


def target(**change):
    return lambda generator: generator.set_target(
        SerpenoidParams(**{**vars(generator.target), **change}))


def rates(**change):
    def apply(generator):
        for name, value in change.items():
            setattr(generator, name, value)
    return apply


@pytest.mark.parametrize('events', [
    pytest.param([(0.0, on), (0.8, off)], id='start-and-stop-ramps'),
    pytest.param([(0.0, on), (0.3, off), (0.5, on)], id='ramps-reversed-half-way'),
    pytest.param([(0.0, on), (0.7, target(beta=1.3))], id='beta-slew'),
    pytest.param([(0.0, on), (0.7, target(alpha=0.3))], id='alpha-slew'),
    pytest.param([(0.0, on), (0.7, target(gamma=-0.1))], id='gamma-slew'),
    pytest.param([(0.0, on), (0.7, target(omega=-1.0))], id='omega-slew-through-zero'),
    pytest.param([(0.0, on), (0.2, target(alpha=0.4, beta=1.3, gamma=-0.1, omega=1.5)),
                  (0.3, off)], id='all-slews-during-the-start-ramp-then-stop'),
    pytest.param([(0.0, on), (0.7, target(beta=1.3, omega=2.0)), (1.0, target(beta=0.5)),
                  (1.1, target(omega=3.5))], id='new-targets-mid-slew'),
    pytest.param([(0.0, on), (0.7, target(beta=1.3, omega=1.0)),
                  (0.9, rates(amplitude_rate=0.2, omega_rate=5.0, ramp_time=0.3)),
                  (1.5, off)], id='rate-limits-changed-mid-slew'),
])
def test_first_points_are_exact_derivatives_through_every_change(events):
    q, dq, ddq = run(make_generator(PAPER), H, 2.8, events)
    assert np.abs(dq).max() > 1.0          # the gait moved
    assert_exact_derivatives(q, dq, ddq, H)


def test_beta_slew_derivatives_are_exact_and_converge_as_h_squared():
    """The defect of issue 11: d(beta)/dt missing from dq, omega rates from ddq.

    Before: dq was off by up to 2*alpha*(i-1)*d(beta)/dt, 4.2 rad/s at joint 8
    (alpha 0.6, amplitude_rate 0.5 rad/s), so the error did not shrink with h.
    """
    errors = []
    for h in (H, H / 2):
        q, dq, ddq = run(make_generator(PAPER), h, 2.4,
                         [(0.0, on), (0.7, target(beta=1.3, omega=2.0))])
        assert_exact_derivatives(q, dq, ddq, h)
        v_error, _, a_error, _ = derivative_check(q, dq, ddq, h)
        errors.append((v_error.max(), a_error.max()))
    (v1, a1), (v2, a2) = errors
    assert v1 < 0.01 and v2 < v1 / 3.0     # O(h^2): halving h divides by ~4
    assert a1 < 0.5 and a2 < a1 / 1.5      # O(h) only at the instants a raw slope turns


@settings(max_examples=8, deadline=None, derandomize=True)
@example(alpha=0.0, beta=1.0, gamma=0.0, omega=0.0, change_at=1.0, stop_at=1.5,
         amplitude_rate=1.5625, omega_rate=4.0, ramp_time=1.0)     # slew starts, CI runs
@example(alpha=0.37587431611394445, beta=1.109375, gamma=0.0, omega=0.0, change_at=1.0,
         stop_at=1.5, amplitude_rate=1.609375, omega_rate=4.0, ramp_time=0.32441060281157397)
@given(alpha=st.floats(0.0, 0.7), beta=st.floats(-1.5, 1.5), gamma=st.floats(-0.15, 0.15),
       omega=st.floats(-4.0, 4.0), change_at=st.floats(0.0, 1.0), stop_at=st.floats(0.5, 1.6),
       amplitude_rate=st.floats(0.2, 2.0), omega_rate=st.floats(0.5, 8.0),
       ramp_time=st.floats(0.2, 1.0))
def test_any_change_keeps_exact_derivatives(alpha, beta, gamma, omega, change_at, stop_at,
                                            amplitude_rate, omega_rate, ramp_time):
    generator = make_generator(PAPER, ramp_time=ramp_time, amplitude_rate=amplitude_rate,
                               omega_rate=omega_rate)
    q, dq, ddq = run(generator, H, 2.4, [
        (0.0, on), (change_at, target(alpha=alpha, beta=beta, gamma=gamma, omega=omega)),
        (stop_at, off)])
    assert_exact_derivatives(q, dq, ddq, H)


def test_slews_respect_their_rate_limits_and_do_not_overshoot():
    generator = make_generator(PAPER, amplitude_rate=0.5, omega_rate=2.0)
    generator.enable(True)
    generator.set_target(SerpenoidParams(alpha=0.3, beta=1.3, gamma=-0.1, omega=1.0))
    previous = generator.current
    for _ in range(1000):
        generator.step(H)
        current = generator.current
        for name, rate in (('alpha', 0.5), ('beta', 0.5), ('gamma', 0.5), ('omega', 2.0)):
            change = getattr(current, name) - getattr(previous, name)
            assert abs(change) <= rate * H * (1 + 1e-9)
            low, high = sorted((getattr(PAPER, name), getattr(generator.target, name)))
            assert low - 1e-12 <= getattr(current, name) <= high + 1e-12
        previous = current
    # Done within |D|/rate + 2*SLEW_SMOOTHING_S (beta: 1 s + 0.4 s), exactly on target.
    assert 1000 * H >= 0.5 / 0.5 + 2 * SLEW_SMOOTHING_S
    assert generator.current == generator.target


@settings(max_examples=15, deadline=None, derandomize=True)
@given(beta=st.floats(-1.5, 1.5), omega=st.floats(-4.0, 4.0), change_at=st.floats(0.0, 0.6),
       steps=st.lists(st.floats(1e-4, 0.05), min_size=5, max_size=40))
def test_the_horizon_is_the_generators_future(beta, omega, change_at, steps):
    """sample(times) now equals sample([0]) after stepping by times, whatever the steps."""
    generator = make_generator(PAPER, ramp_time=0.4)
    generator.enable(True)
    t = 0.0
    while t < change_at:
        generator.step(0.013)
        t += 0.013
    generator.set_target(SerpenoidParams(alpha=0.4, beta=beta, gamma=-0.05, omega=omega))
    if change_at > 0.3:
        generator.enable(False)
    times = np.cumsum([0.0, *steps])
    predicted = generator.sample(times)
    for k, dt in enumerate(steps, start=1):
        generator.step(dt)
        now = generator.sample([0.0])
        for name in ('q', 'dq', 'ddq'):
            np.testing.assert_allclose(getattr(now, name)[0], getattr(predicted, name)[k],
                                       rtol=0, atol=1e-9, err_msg=name)
