"""The emulated firmware with a hand-driven clock: watchdog, enable rules, faults."""
import can
import pytest

from snake_description.description import load_description
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.emulator import EmulatorCore, FaultInjection
from snake_hw_bridge.core.loopback import virtual_config

DESCRIPTION = load_description()


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def setup():
    config = virtual_config()
    clock = Clock()
    emulator = EmulatorCore.open(config, DESCRIPTION, clock=clock, threaded=False)
    host = can.Bus(interface='virtual', channel=config.channel)
    yield emulator, host, clock
    emulator.close()
    host.shutdown()


def deliver(emulator, host, frame):
    """Hand a host frame to the emulator directly (no thread reads its bus: lock step)."""
    emulator.on_message(frame)


def states(emulator):
    return set(emulator.states.values())


def test_enable_needs_a_heartbeat_and_the_watchdog_stops_every_module(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    deliver(emulator, host, p.enable_frame(True))
    assert states(emulator) == {proto.ModuleState.DISABLED}
    assert any('enable refused: no host heartbeat' in t for _, t in emulator.events)
    deliver(emulator, host, p.heartbeat_frame(proto.HostState.DISABLED))
    deliver(emulator, host, p.enable_frame(True))
    assert states(emulator) == {proto.ModuleState.ENABLED}
    clock.now += proto.FIRMWARE_WATCHDOG_TIMEOUT_S * 0.9
    emulator.tick()
    assert states(emulator) == {proto.ModuleState.ENABLED}
    clock.now += proto.FIRMWARE_WATCHDOG_TIMEOUT_S * 0.2
    emulator.tick()
    assert states(emulator) == {proto.ModuleState.WATCHDOG_STOP}
    lines = {t for _, t in emulator.events}
    assert {f'module {n} watchdog stop' for n in DESCRIPTION.can.node_ids} <= lines


def test_sync_answers_with_feedback_echoing_the_counter(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    deliver(emulator, host, p.sync_frame(42))
    replies = [host.recv(1.0) for _ in range(DESCRIPTION.n_joints)]
    records = [p.decode(r) for r in replies]
    assert sorted(r.node_id for r in records) == list(DESCRIPTION.can.node_ids[:DESCRIPTION.n_joints])
    assert {r.sync_echo for r in records} == {42}


def test_setpoints_apply_at_sync_only(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    deliver(emulator, host, p.heartbeat_frame(proto.HostState.ENABLED))
    deliver(emulator, host, p.enable_frame(True))
    for frame in p.setpoint_frames([0.3] * DESCRIPTION.n_joints, [0.0] * DESCRIPTION.n_joints):
        deliver(emulator, host, frame)
    assert list(emulator.servos.q_ref) == [0.0] * DESCRIPTION.n_joints
    deliver(emulator, host, p.sync_frame(1))
    assert emulator.servos.q_ref == pytest.approx([0.3] * DESCRIPTION.n_joints, abs=1e-4)


def test_estop_latches_until_enable(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    deliver(emulator, host, p.heartbeat_frame(proto.HostState.ENABLED))
    deliver(emulator, host, p.enable_frame(True))
    deliver(emulator, host, p.estop_frame())
    deliver(emulator, host, p.enable_frame(False))
    assert states(emulator) == {proto.ModuleState.ESTOP}
    deliver(emulator, host, p.enable_frame(True))
    assert states(emulator) == {proto.ModuleState.ENABLED}


def test_faulted_module_refuses_to_enable_until_cleared(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    emulator.set_faults(FaultInjection(faulted=frozenset({2}), fault_code=proto.FaultCode.ENCODER))
    deliver(emulator, host, p.heartbeat_frame(proto.HostState.ENABLED))
    deliver(emulator, host, p.enable_frame(True))
    assert emulator.states[2] is proto.ModuleState.FAULT
    assert emulator.states[1] is proto.ModuleState.ENABLED
    assert ('module 2 fault ENCODER') in {t for _, t in emulator.events}
    emulator.set_faults(FaultInjection())
    assert emulator.states[2] is proto.ModuleState.DISABLED


@pytest.mark.parametrize('faults, match', [
    (FaultInjection(silent=frozenset({12})), 'unknown node ids'),
    (FaultInjection(reply_delay_s=-1.0), 'reply_delay_s'),
    (FaultInjection(faulted=frozenset({1}), fault_code=proto.FaultCode.NONE), 'fault_code'),
])
def test_bad_fault_injection_is_refused(setup, faults, match):
    with pytest.raises(ValueError, match=match):
        setup[0].set_faults(faults)


def test_a_state_change_sends_status_at_once_not_only_every_period(setup):
    emulator, host, clock = setup
    p = emulator.protocol
    deliver(emulator, host, p.heartbeat_frame(proto.HostState.ENABLED))
    deliver(emulator, host, p.enable_frame(True))         # no tick: the period has not run
    statuses = [p.decode(f) for f in iter(lambda: host.recv(0.05), None)]
    assert sorted(s.node_id for s in statuses) == list(DESCRIPTION.can.node_ids)
    assert {s.state for s in statuses} == {proto.ModuleState.ENABLED}
    deliver(emulator, host, p.enable_frame(True))         # already enabled: nothing new
    assert host.recv(0.05) is None
    emulator.set_faults(FaultInjection(silent=frozenset({3})))
    deliver(emulator, host, p.estop_frame())
    statuses = [p.decode(f) for f in iter(lambda: host.recv(0.05), None)]
    assert sorted(s.node_id for s in statuses) == [n for n in DESCRIPTION.can.node_ids if n != 3]
    assert {s.state for s in statuses} == {proto.ModuleState.ESTOP}


def test_answer_latency_is_stated_in_the_diagnostics():
    """Issue 12, item 7: under load the emulator answered 96-350 ms late, unsaid."""
    config = virtual_config()
    wall = Clock()
    emulator = EmulatorCore.open(config, DESCRIPTION, clock=Clock(), wall_clock=wall,
                                 threaded=False)
    try:
        protocol = emulator.protocol
        for counter, late_s in enumerate((0.001, 0.096, 0.350)):
            sync = protocol.sync_frame(counter)
            sync.timestamp = wall.now
            wall.now += late_s                   # the Notifier thread picks it up late
            emulator.on_message(sync)
        latency = {i.name: i for i in emulator.diagnostics()}['module emulator']
        values = dict(latency.values)
        assert values['answer_latency_window'] == '3'
        assert float(values['answer_latency_max_ms']) == pytest.approx(350.0)
        assert float(values['answer_latency_last_ms']) == pytest.approx(350.0)
        assert float(values['answer_latency_mean_ms']) == pytest.approx(149.0)
        assert latency.level.name == 'WARN' and '350.0 ms at worst' in latency.message
    finally:
        emulator.close()
