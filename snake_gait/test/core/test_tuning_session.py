"""TuningSession: a tuning run's timing and its stops, driven by a stand-in stack."""
import dataclasses

import pytest

from snake_gait.core.serpenoid import SerpenoidParams
from snake_gait.core.tuner import GaitTuner, TunerBounds
from snake_gait.core.tuning_session import MonitorWindow, TuningSession, TuningState

START = SerpenoidParams(alpha=0.7, beta=0.8, gamma=0.0, omega=1.856)
TARGET = 0.05


def session(trials=4, settle_periods=2.0):
    return TuningSession(lambda: GaitTuner(TARGET, START, TunerBounds()), START,
                         trials=trials, settle_periods=settle_periods)


def power_of(gait):
    """A stand-in robot: power grows with the amplitude, speed with omega."""
    return 0.1 + gait.alpha ** 2, 0.027 * gait.omega


def run_trial(s, gait, t0):
    """The gait node reaches ``gait`` at t0 + 1 s; the monitor reports every second."""
    s.gait_status(dataclasses.replace(gait, alpha=gait.alpha - 0.01), t0 + 0.5)  # slewing
    assert s.state is TuningState.SLEWING
    s.gait_status(gait, t0 + 1.0)
    assert s.state is TuningState.SETTLING
    settled = t0 + 1.0 + 2.0 * gait.period
    assert s.settled_at_s == pytest.approx(settled)
    power, speed = power_of(gait)
    # Windows starting before the trial settled, or without a whole period, do not count.
    assert s.monitor_window(MonitorWindow(settled - 0.1, 3, power, speed)) is None
    assert s.monitor_window(MonitorWindow(settled + 0.1, 0, power, speed)) is None
    assert "monitor's window_s must be longer" in s.reason
    tried = len(s.history)
    following = s.monitor_window(MonitorWindow(settled + 0.1, 1, power, speed))
    assert len(s.history) == tried + 1 and s.history[-1].power_in == power
    return following, settled + 10.0


def test_each_trial_is_measured_only_after_it_settled_and_the_run_ends_at_the_best():
    s = session(trials=4)
    gait, t = s.enable(), 0.0
    assert s.state is TuningState.SLEWING and gait == s.trial_gait
    for _ in range(4):
        gait, t = run_trial(s, gait, t)
    assert s.state is TuningState.DONE
    best = s.best
    assert gait == best.gait and best.cost == min(trial.cost for trial in s.history)
    assert best.gait.omega * 0.027 == pytest.approx(TARGET)     # rescaled to the target
    assert s.monitor_window(MonitorWindow(t + 100, 5, 1.0, 0.05)) is None   # done: no more


def test_a_fault_stops_at_the_best_gait_or_the_start_gait_before_any_measurement():
    s = session()
    s.enable()
    assert s.fault('bridge_node: bridge: e-stop') == START     # nothing measured: the start
    assert s.state is TuningState.STOPPED and 'e-stop' in s.reason
    assert s.fault('again') is None                              # already stopped
    s = session(trials=6)
    gait, t = s.enable(), 0.0
    for _ in range(3):
        gait, t = run_trial(s, gait, t)
    assert s.fault('module 3 fault OVERCURRENT') == s.best.gait
    assert s.monitor_window(MonitorWindow(t + 100, 5, 1.0, 0.05)) is None


def test_disable_keeps_the_best_and_enable_after_a_stop_starts_afresh():
    s = session(trials=6)
    gait, t = s.enable(), 0.0
    gait, t = run_trial(s, gait, t)
    assert s.disable() == s.best.gait and s.state is TuningState.IDLE
    # Enabled again after a disable: it goes on with the same history.
    assert s.enable() is not None and len(s.history) == 1
    s.fault('x')
    assert s.enable() is not None and s.history == []           # after a stop: a fresh run


def test_a_refused_gait_stops_the_run_and_sends_nothing():
    s = session()
    s.enable()
    s.gait_refused('alpha must be <= 0.78')
    assert s.state is TuningState.STOPPED and 'alpha must be' in s.reason
    assert s.gait_status(START, 1.0) is None and s.state is TuningState.STOPPED


@pytest.mark.parametrize('arguments,message', [
    (dict(trials=1), 'trials must be >= 2'),
    (dict(trials=4, settle_periods=-1.0), 'settle_periods must be >= 0'),
    (dict(trials=4, measure_periods=0), 'measure_periods must be >= 1'),
])
def test_bad_run_settings_are_refused_with_a_reason(arguments, message):
    with pytest.raises(ValueError, match=message):
        TuningSession(lambda: GaitTuner(TARGET, START), START, **arguments)
