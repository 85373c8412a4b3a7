"""The bridge's state machine alone: no bus, no thread, no clock but the test's.

``BridgeMachine.handle(event, now_s)`` answers with frames; a scripted BridgeIO (the
shell's public contract over its private hooks) decides which of them the "bus"
refuses, so what a refused frame changes is checked frame by frame.
"""
import can
import pytest

from snake_description.description import load_description
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeIO, carry_out
from snake_hw_bridge.core.bridge_machine import (
    BridgeMachine,
    EnableRequest,
    EstopRequest,
    FrameReceived,
    Tick,
    Watch,
)
from snake_hw_bridge.core.bridge_state import BridgeSettings, BridgeState
from snake_hw_bridge.core.canbus import BusHealth

DESCRIPTION = load_description()
PROTOCOL = proto.Protocol.for_description(DESCRIPTION)
SETTINGS = BridgeSettings(command_timeout_s=1e3, disable_timeout_s=2e3)
CYCLE_IDS = [*proto.SETPOINT_IDS, proto.SYNC_ID]


class ScriptedIO(BridgeIO):
    """Refuses the frames ``refuse(frame)`` names, as a full transmit queue would."""

    def __init__(self, health: BusHealth):
        super().__init__(health)
        self.refuse = lambda frame: False
        self.sent: list[tuple[int, bool]] = []        # (arbitration id, went out)
        self.offered: list[tuple[can.Message, bool]] = []   # every frame, went out, in order
        self.heartbeats: list[proto.HostState] = []

    def _send_frame(self, frame: can.Message) -> None:
        refused = self.refuse(frame)
        self.offered.append((frame, not refused))
        self.sent.append((frame.arbitration_id, not refused))
        if refused:
            raise can.CanOperationError('Transmit buffer full')

    def _set_heartbeat(self, frame: can.Message) -> None:
        self.heartbeats.append(proto.HostState(frame.data[0]))


class Machine:
    def __init__(self):
        self.machine = BridgeMachine(DESCRIPTION, SETTINGS)
        self.io = ScriptedIO(self.machine.health)
        self.now_s = 100.0

    def run(self, event):
        return carry_out(self.machine, event, self.now_s, self.io)

    def cycle(self, state=proto.ModuleState.ENABLED) -> list[tuple[int, bool]]:
        """Every module answers the last SYNC (and reports ``state``), then one control
        cycle as BridgeCore.step runs it: what it sent."""
        for node in PROTOCOL.servo_node_ids:
            self.run(FrameReceived(PROTOCOL.feedback_frame(
                node, 0.1, 0.0, 0.0, state, max(self.machine.last_sync, 0))))
        for node in PROTOCOL.node_ids:
            self.run(FrameReceived(PROTOCOL.status_frame(
                node, 24.0, 30.0, proto.FaultCode.NONE, state)))
        self.io.sent.clear()
        self.now_s += SETTINGS.period_s
        self.run(Watch())
        self.run(Tick())
        return list(self.io.sent)

    def heard(self) -> 'Machine':
        """Disabled, every module heard (the first answers echo a SYNC not sent yet)."""
        for _ in range(3):
            assert self.cycle() == [(proto.SYNC_ID, True)]     # disabled: SYNC only
        return self

    def enabled(self) -> 'Machine':
        self.heard()
        assert self.run(EnableRequest(True)) == (True, 'enabled')
        for _ in range(SETTINGS.feedback_timeout_cycles + 2):    # past the enable's grace
            self.cycle()
        assert self.machine.state is BridgeState.ENABLED
        return self


def test_a_cycle_sends_its_setpoints_then_the_sync():
    rig = Machine().enabled()
    sync = rig.machine.last_sync
    assert rig.cycle() == [(i, True) for i in CYCLE_IDS]
    assert rig.machine.last_sync == (sync + 1) % 256
    assert rig.io.heartbeats == [proto.HostState.ENABLED]


@pytest.mark.parametrize('refused', proto.SETPOINT_IDS)
def test_a_refused_setpoint_ends_the_cycle_before_its_sync(refused):
    rig = Machine().enabled()
    sync, setpoints = rig.machine.last_sync, rig.machine.last_setpoints
    rig.io.refuse = lambda frame: frame.arbitration_id == refused
    sent = rig.cycle()
    # Up to the refused one, nothing after it: the modules keep the last complete set.
    upto = proto.SETPOINT_IDS.index(refused)
    assert sent == [(i, True) for i in proto.SETPOINT_IDS[:upto]] + [(refused, False)]
    assert rig.machine.last_sync == sync and rig.machine.last_setpoints is setpoints
    assert rig.machine.counts['cycles_without_sync'] == 1
    assert rig.machine.health.tx_queue_full == 1
    rig.io.refuse = lambda frame: False
    assert rig.cycle() == [(i, True) for i in CYCLE_IDS]
    assert rig.machine.last_sync == (sync + 1) % 256
    assert rig.machine.last_setpoints is not setpoints


def test_a_refused_enable_is_owed_until_it_goes_out():
    rig = Machine().heard()
    rig.io.refuse = lambda frame: frame.arbitration_id == proto.ENABLE_ID
    rig.io.sent.clear()
    assert rig.run(EnableRequest(True)) == (True, 'enabled')
    assert rig.io.sent == [(proto.ENABLE_ID, False)]
    assert rig.cycle()[0] == (proto.ENABLE_ID, False)     # still refused: still owed
    rig.io.refuse = lambda frame: False
    assert rig.cycle() == [(proto.ENABLE_ID, True), *((i, True) for i in CYCLE_IDS)]
    assert rig.cycle() == [(i, True) for i in CYCLE_IDS]  # paid: not sent again


def test_an_estop_drops_an_owed_enable_and_repeats_while_latched():
    rig = Machine().heard()
    rig.io.refuse = lambda frame: frame.arbitration_id == proto.ENABLE_ID
    rig.run(EnableRequest(True))
    rig.io.refuse = lambda frame: False
    rig.io.sent.clear()
    assert rig.run(EstopRequest()) == 'emergency stop sent: e-stop service'
    assert rig.io.sent == [(proto.ESTOP_ID, True)]
    assert rig.machine.state is BridgeState.ESTOP
    assert rig.io.heartbeats[-1] is proto.HostState.ESTOP
    # The owed ENABLE never follows; the ESTOP repeats every ESTOP_REPEAT_PERIOD_S.
    cycles = [rig.cycle() for _ in range(round(3 * proto.ESTOP_REPEAT_PERIOD_S
                                                / SETTINGS.period_s))]
    assert all(sent[-1] == (proto.SYNC_ID, True) and (proto.ENABLE_ID, True) not in sent
               and proto.SETPOINT_IDS[0] not in dict(sent) for sent in cycles)
    repeats = [k for k, sent in enumerate(cycles) if (proto.ESTOP_ID, True) in sent]
    gap = round(proto.ESTOP_REPEAT_PERIOD_S / SETTINGS.period_s)     # to a cycle
    assert len(repeats) >= 2 and set(map(int.__sub__, repeats[1:], repeats)) <= {gap, gap + 1}
    assert rig.machine.state is BridgeState.ESTOP


def test_a_fault_s_refused_disable_goes_again_in_its_cycle_and_nothing_older_after_it():
    rig = Machine().enabled()
    rig.io.refuse = lambda frame: frame.arbitration_id == proto.ENABLE_ID
    sent = rig.cycle(state=proto.ModuleState.DISABLED)     # modules drop out: a fault
    assert rig.machine.state is BridgeState.FAULT
    assert sent == [(proto.ENABLE_ID, False), (proto.ENABLE_ID, False), (proto.SYNC_ID, True)]
    rig.io.refuse = lambda frame: False
    rig.io.sent.clear()
    sent = rig.cycle(state=proto.ModuleState.DISABLED)
    assert sent == [(proto.ENABLE_ID, True), (proto.SYNC_ID, True)]
    assert rig.io.offered[-2][0].data[0] == 0               # ENABLE(False), the owed one


def test_an_enable_still_owed_when_a_fault_disables_never_goes_out():
    rig = Machine().heard()
    refusing = True                                        # ENABLE(True) refused until then
    rig.io.refuse = lambda frame: refusing and frame.arbitration_id == proto.ENABLE_ID \
        and frame.data[0] == 1
    rig.run(EnableRequest(True))
    for _ in range(SETTINGS.feedback_timeout_cycles + 2):  # never enabled: past the grace
        rig.cycle(state=proto.ModuleState.DISABLED)
    assert rig.machine.state is BridgeState.FAULT
    refusing = False
    for _ in range(3):
        rig.cycle(state=proto.ModuleState.DISABLED)
    enables = [(frame.data[0], went_out) for frame, went_out in rig.io.offered
               if frame.arbitration_id == proto.ENABLE_ID]
    assert (1, True) not in enables and enables[-1] == (0, True), enables


def test_a_module_reporting_estop_gives_one_estop_in_that_cycle():
    rig = Machine().enabled()
    sent = rig.cycle(state=proto.ModuleState.ESTOP)
    assert rig.machine.state is BridgeState.ESTOP
    assert sent.count((proto.ESTOP_ID, True)) == 1, sent


def test_a_refused_sync_keeps_its_counter_for_the_next():
    rig = Machine().enabled()
    sync = rig.machine.last_sync
    rig.io.refuse = lambda frame: frame.arbitration_id == proto.SYNC_ID
    assert rig.cycle()[-1] == (proto.SYNC_ID, False)
    assert rig.machine.last_sync == sync
    rig.io.refuse = lambda frame: False
    rig.cycle()
    assert rig.machine.last_sync == (sync + 1) % 256
    assert rig.io.offered[-1][0].data[0] == (sync + 1) % 256
