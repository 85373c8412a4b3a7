"""The emulator's servo model against closed-form behaviour."""
import dataclasses
import math

import numpy as np
import pytest

from snake_description.description import load_description
from snake_description.servo_law import ServoLaw
from snake_hw_bridge.core.servo_model import MAX_SUBSTEPS, Drive, ServoBank, ServoParams

PARAMS = ServoParams.from_description(load_description(), damping=0.05)


def bank(n=3):
    servos = ServoBank(n, PARAMS)
    servos.drive[:] = Drive.ACTIVE
    return servos


def test_step_response_settles_without_overshoot_inside_the_limits():
    servos = bank()
    servos.q_ref[:] = [0.5, -0.3, 1.0]
    peak_tau, peak_dq, history = 0.0, 0.0, []
    for _ in range(500):
        servos.advance(0.002)
        peak_tau = max(peak_tau, np.max(np.abs(servos.tau)))
        peak_dq = max(peak_dq, np.max(np.abs(servos.dq)))
        history.append(servos.q.copy())
    np.testing.assert_allclose(servos.q, servos.q_ref, atol=1e-3)
    assert peak_tau <= PARAMS.torque_limit + 1e-12 and peak_dq <= PARAMS.velocity_limit
    # kd^2 > 4 kp J: overdamped, so never past the reference.
    assert PARAMS.kd ** 2 > 4 * PARAMS.kp * PARAMS.inertia
    history = np.array(history)
    assert np.all(history * np.sign(servos.q_ref) <= np.abs(servos.q_ref) + 1e-9)


def test_constant_velocity_tracking_needs_the_damping_torque():
    """Following q_ref = v*t at steady state, J*ddq = 0, so the motor supplies b*v."""
    servos = bank(1)
    v, h = 2.0, PARAMS.max_substep_s
    torques = []
    for k in range(1400):           # 0.7 s: about 28 time constants of the slow pole
        servos.set_reference(0, v * k * h, v)
        servos.advance(h)
        torques.append(servos.tau[0])
    assert servos.dq[0] == pytest.approx(v, rel=1e-3)
    assert np.mean(torques[-200:]) == pytest.approx(PARAMS.damping * v, rel=0.02)


def test_reference_moves_on_with_the_velocity_setpoint_for_a_while_only():
    servos = bank(1)
    v = 1.0
    servos.set_reference(0, 0.0, v)
    servos.advance(5 * PARAMS.interpolation_horizon_s)
    # The reference stopped at v * horizon; the servo settles there, not further.
    assert servos.q[0] == pytest.approx(v * PARAMS.interpolation_horizon_s, abs=2e-3)
    for _ in range(200):
        servos.advance(0.005)
    assert servos.q[0] == pytest.approx(v * PARAMS.interpolation_horizon_s, abs=1e-3)


def test_limp_servo_coasts_down_exponentially():
    servos = ServoBank(1, PARAMS)
    servos.dq[:] = 1.0
    servos.advance(0.02)
    expected = math.exp(-PARAMS.damping / PARAMS.inertia * 0.02)
    assert servos.dq[0] == pytest.approx(expected, rel=0.01)
    assert servos.tau[0] == 0.0


def test_brake_holds_still():
    servos = bank(1)
    servos.dq[:] = 3.0
    servos.drive[:] = Drive.BRAKE
    q = servos.q.copy()
    servos.advance(0.1)
    assert servos.dq[0] == 0.0 and servos.q[0] == pytest.approx(q[0])


def test_result_does_not_depend_on_how_time_is_cut():
    a, b = bank(), bank()
    for s in (a, b):
        s.q_ref[:] = [0.4, -0.4, 0.2]
    a.advance(0.1)
    for _ in range(100):
        b.advance(0.001)
    np.testing.assert_allclose(a.q, b.q, atol=2e-3)


def test_small_step_response_matches_an_adaptive_ode_solution():
    """Unsaturated (kp * 0.05 rad = 1 N*m < the limit): the linear ODE, solved by scipy."""
    from scipy.integrate import solve_ivp
    step, duration = 0.05, 0.2

    def rhs(_t, x):
        q, dq = x
        return [dq, (PARAMS.kp * (step - q) - (PARAMS.kd + PARAMS.damping) * dq) / PARAMS.inertia]
    times = np.linspace(0.005, duration, 40)
    exact = solve_ivp(rhs, (0.0, duration), [0.0, 0.0], t_eval=times, rtol=1e-10, atol=1e-12).y[0]
    servos = bank(1)
    servos.q_ref[:] = step
    simulated = []
    for _ in times:
        servos.advance(0.005)
        simulated.append(servos.q[0])
    assert np.max(np.abs(np.array(simulated) - exact)) < 0.02 * step


def test_sub_steps_beyond_the_explicit_stability_limit_stay_stable():
    """Explicit Euler diverges above h = 2*J/(kd + b) ~ 5 ms; backward Euler does not."""
    coarse = dataclasses.replace(PARAMS, max_substep_s=0.02)
    servos = ServoBank(3, coarse)
    servos.drive[:] = Drive.ACTIVE
    servos.q_ref[:] = [0.5, -0.3, 1.0]
    for _ in range(50):
        servos.advance(0.02)
        assert np.all(np.abs(servos.q) <= np.abs(servos.q_ref) + 1e-9)
    np.testing.assert_allclose(servos.q, servos.q_ref, atol=1e-3)


def test_a_long_gap_costs_a_bounded_number_of_sub_steps(monkeypatch):
    servos = bank(1)
    servos.q_ref[:] = 0.3
    ages = []
    original = servos._aged_reference
    monkeypatch.setattr(servos, '_aged_reference', lambda h: ages.append(h) or original(h))
    servos.advance(1.0)                   # 2000 sub-steps of 0.5 ms if uncapped
    assert len(ages) == MAX_SUBSTEPS
    assert servos.q[0] == pytest.approx(0.3, abs=1e-3)


@pytest.mark.parametrize('rate_hz', [100.0, 75.0])
def test_power_fed_back_at_sync_is_what_the_load_takes_when_syncs_come_late(rate_hz):
    """Energy balance at the SYNC samples: over whole periods of a steady swing the
    motor's mean power tau*dq is the damping's b<dq^2> (J's kinetic energy returns
    each period), also when the SYNCs are late and jittered (a loaded host). A
    reference that froze in the late part of each gap made the reported torque the
    kd term's braking one and this mean negative."""
    servos = bank(1)
    amplitude, omega = 1.4, 3.0           # rad, rad/s: the gait's peak joint swing
    rng = np.random.default_rng(1)
    t, power, speed_squared = 0.0, [], []
    periods = 6
    while t < periods * 2 * math.pi / omega:
        servos.set_reference(0, amplitude * math.sin(omega * t),
                             amplitude * omega * math.cos(omega * t))
        gap = (1.0 + 0.1 * rng.standard_normal()) / rate_hz
        servos.advance(gap)
        t += gap
        if t > 2 * math.pi / omega:        # past the first period's start transient
            power.append(servos.tau[0] * servos.dq[0])
            speed_squared.append(servos.dq[0] ** 2)
    assert np.mean(power) == pytest.approx(PARAMS.damping * np.mean(speed_squared), rel=0.05)


def test_at_speed_the_servo_drives_with_the_envelope_of_the_simulators_law():
    """The emulator's servo law is the description's (snake_description.servo_law), the
    simulator's too: a servo chasing a reference far ahead drives with the envelope's
    torque, which falls with speed, so it settles where that torque meets the load's
    damping, tl (1 - v/v0) = b v (5.58 rad/s here), short of the 6 rad/s no-load speed."""
    description = load_description()
    assert PARAMS.law == ServoLaw.from_description(description)
    servos = bank(1)
    servos.q[:] = -1.5
    for _ in range(200):                                  # 0.1 s, ~50 time constants
        servos.set_reference(0, servos.q[0] + 1.0, PARAMS.velocity_limit)
        servos.advance(PARAMS.max_substep_s)
    terminal = PARAMS.torque_limit / (PARAMS.damping + PARAMS.torque_limit / PARAMS.velocity_limit)
    assert servos.dq[0] == pytest.approx(terminal, rel=1e-3)
    assert servos.tau[0] == pytest.approx(PARAMS.law.torque_bounds(servos.dq[0])[1], rel=1e-3)
    assert servos.tau[0] == pytest.approx(PARAMS.damping * terminal, rel=1e-3)
