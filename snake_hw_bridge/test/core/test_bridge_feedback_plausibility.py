"""FEEDBACK plausibility and fault confirmation at the bridge core (issue 12, item 4).

The bridge is driven by hand: each cycle every module "answers" the last SYNC with a
genuine FEEDBACK and STATUS injected into the receive queue, on a hand-driven clock,
so the bridge stays enabled while random frames arrive among the genuine ones.
"""
import random

import can
import pytest

from snake_description.description import load_description
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeCore, BridgeSettings, BridgeState
from snake_hw_bridge.core.loopback import virtual_config

DESCRIPTION = load_description()
PROTOCOL = proto.Protocol.for_description(DESCRIPTION)
KNOWN_IDS = sorted({m.frame_id for m in PROTOCOL.used_messages()})
COUNTERS = tuple(f'rx_{k.value}' for k in proto.FrameErrorKind)
# Moving for the whole run: no command timeout on the hand-driven clock.
SETTINGS = BridgeSettings(command_timeout_s=1e3, disable_timeout_s=2e3)
PERIOD_S = SETTINGS.period_s
# The frame the adversarial run measured: FEEDBACK_8, STATE=FAULT, -3.105 rad, -22.6 rad/s.
MEASURED_FRAME = can.Message(arbitration_id=0x188, is_extended_id=False,
                             data=bytes.fromhex('b386d8a7d944040f'))


class Rig:
    def __init__(self):
        self.bridge = BridgeCore.open(virtual_config(), DESCRIPTION, SETTINGS)
        self.now_s = 100.0
        self.faults: list[str] = []
        self.estops: list[str] = []

    def answer(self) -> None:
        """Every module answers the last SYNC (FEEDBACK) and reports ENABLED (STATUS)."""
        for node in PROTOCOL.servo_node_ids:
            self.inject(PROTOCOL.feedback_frame(node, 0.0, 0.0, 0.0, proto.ModuleState.ENABLED,
                                                max(self.bridge.last_sync, 0)))
        for node in PROTOCOL.node_ids:
            self.inject(PROTOCOL.status_frame(node, 24.0, 30.0, proto.FaultCode.NONE,
                                              proto.ModuleState.ENABLED))

    def inject(self, frame: can.Message) -> None:
        self.bridge.rx.on_message_received(frame)    # as the Notifier thread would

    def cycle(self, frames=()) -> None:
        self.answer()
        for frame in frames:
            self.inject(frame)
        self.now_s += PERIOD_S
        self.bridge.step(self.now_s)
        if self.bridge.state in (BridgeState.FAULT, BridgeState.ESTOP):
            # A valid ESTOP frame (1 byte, 2 of 256 values) is honoured by design: any
            # node may stop the robot; counted apart, it is not a fault.
            (self.faults if self.bridge.state is BridgeState.FAULT
             else self.estops).append(self.bridge.reason)
            ok, message = self.bridge.enable(True, self.now_s)   # count on, not stop
            assert ok, message

    def enabled(self) -> 'Rig':
        for _ in range(3):
            self.cycle()
        ok, message = self.bridge.enable(True, self.now_s)
        assert ok, message
        for _ in range(SETTINGS.feedback_timeout_cycles + 2):    # past the enable grace
            self.cycle()
        assert self.bridge.state is BridgeState.ENABLED and not self.faults
        return self

    def accounted(self) -> tuple[int, int]:
        counts = self.bridge.counts
        return counts['rx_frames'], counts['rx_valid'] + sum(counts[c] for c in COUNTERS) \
            + self.bridge.health.error_frames


@pytest.fixture
def rig():
    r = Rig()
    yield r.enabled()
    r.bridge.close()


def random_frame(rng: random.Random) -> can.Message:
    """Mostly frames on the robot's ids with their DBC length (those decode sometimes)."""
    ident = rng.choice(KNOWN_IDS) if rng.random() < 0.8 else rng.randrange(0x800)
    try:
        length = PROTOCOL.db.get_message_by_frame_id(ident).length
    except KeyError:
        length = 8
    if rng.random() < 0.1:
        length = rng.randrange(9)
    return can.Message(arbitration_id=ident, is_extended_id=False,
                       data=bytes(rng.randrange(256) for _ in range(length)))


def test_5000_random_frames_latch_no_fault_and_are_all_counted(rig):
    rng = random.Random(20240612)
    frames = [MEASURED_FRAME] + [random_frame(rng) for _ in range(4999)]
    for k in range(0, len(frames), 5):
        rig.cycle(frames[k:k + 5])
    assert rig.faults == []
    assert rig.bridge.state is BridgeState.ENABLED
    print(f'faults latched {len(rig.faults)}, e-stop frames {len(rig.estops)}, '
          f'implausible {rig.bridge.counts["rx_implausible"]}, valid {rig.bridge.counts["rx_valid"]}')
    received, bucketed = rig.accounted()
    assert received == bucketed
    counts = rig.bridge.counts
    assert counts['rx_implausible'] > 0
    bus = {i.name: i for i in rig.bridge.diagnostics(rig.now_s)}['can bus']
    assert dict(bus.values)['rx_implausible'] == str(counts['rx_implausible'])
    assert 'malformed' in bus.message


def test_the_measured_frame_is_implausible_not_a_fault(rig):
    before = rig.bridge.counts['rx_implausible']
    rig.cycle([MEASURED_FRAME])
    assert rig.bridge.counts['rx_implausible'] == before + 1
    assert 'POSITION -3.1053 rad beyond the stop' in rig.bridge.last_rx_error
    assert rig.faults == []


@pytest.mark.parametrize('position, velocity, echo_back, what', [
    (1.5708 + proto.FEEDBACK_POSITION_MARGIN_RAD + 0.01, 0.0, 0, 'POSITION'),
    (0.0, -(DESCRIPTION.limits.velocity * proto.FEEDBACK_VELOCITY_FACTOR + 0.1), 0, 'VELOCITY'),
    (0.0, 0.0, SETTINGS.feedback_timeout_cycles + 1, 'SYNC_ECHO'),
])
def test_each_plausibility_bound(rig, position, velocity, echo_back, what):
    frame = PROTOCOL.feedback_frame(3, position, velocity, 0.0, proto.ModuleState.ENABLED,
                                    rig.bridge.last_sync - echo_back)
    before = rig.bridge.counts['rx_implausible']
    rig.cycle([frame])
    assert rig.bridge.counts['rx_implausible'] == before + 1
    assert what in rig.bridge.last_rx_error


def test_within_the_bounds_is_valid(rig):
    limit = DESCRIPTION.limits
    frame = PROTOCOL.feedback_frame(3, limit.position + 0.05, 1.5 * limit.velocity, 0.0,
                                    proto.ModuleState.ENABLED, rig.bridge.last_sync - 3)
    before = rig.bridge.counts['rx_implausible']
    rig.cycle([frame])
    assert rig.bridge.counts['rx_implausible'] == before


def test_a_plausible_feedback_fault_alone_does_not_latch(rig):
    bridge = rig.bridge
    frame = PROTOCOL.feedback_frame(8, 0.1, 0.0, 0.0, proto.ModuleState.FAULT, bridge.last_sync)
    # Its STATUS must not follow in the same cycle: answer() sends FEEDBACK and STATUS
    # first, then the extra frame, so no STATUS confirms it.
    rig.cycle([frame])
    assert rig.faults == []
    module = bridge.modules[7]
    assert module.unconfirmed_reports == 1
    assert any('FEEDBACK says FAULT, waiting for its STATUS' in t for _, t in bridge.events)
    values = dict({i.name: i for i in bridge.diagnostics(rig.now_s)}[module.label].values)
    assert values['unconfirmed_state_reports'] == '1'


@pytest.mark.parametrize('code, text', [
    (proto.FaultCode.OVERCURRENT, 'module 4 (joint_4) fault OVERCURRENT (motor over-current)'),
    (proto.FaultCode.NONE, 'module 4 (joint_4) fault: STATUS reports state FAULT without a '
                           'fault code'),
])
def test_a_status_fault_latches_and_says_what_it_is(rig, code, text):
    rig.answer()
    rig.inject(PROTOCOL.status_frame(4, 24.0, 30.0, code, proto.ModuleState.FAULT))
    rig.bridge.step(rig.now_s + PERIOD_S)
    assert rig.bridge.state is BridgeState.FAULT
    assert rig.bridge.reason == text


def _trajectory(bridge, start_s, now_s):
    names = list(bridge.joint_names)
    zeros = [[0.0] * len(names)] * 2
    bridge.set_trajectory(names, [0.0, 0.2], zeros, zeros, start_s, now_s)


@pytest.mark.parametrize('skew_s', [1e6, -1e6])
def test_a_skewed_header_stamp_is_warned_throttled_and_counted(rig, skew_s):
    """Issue 12, item 7: stamps +-1e6 s from now were accepted silently."""
    bridge = rig.bridge
    for _ in range(20):                    # 20 trajectories within 0.1 s: one warning
        _trajectory(bridge, rig.now_s + skew_s, rig.now_s)
        rig.cycle()
    warnings = [t for _, t in bridge.events if 'header stamp' in t]
    assert len(warnings) == 1 and f'{skew_s:+.3g} s' in warnings[0]
    values = dict({i.name: i for i in bridge.diagnostics(rig.now_s)}['bridge'].values)
    assert values['stamps_skewed'] == '20'
    assert float(values['last_stamp_skew_s']) == pytest.approx(skew_s, rel=1e-6)
    rig.now_s += 1.0                       # a second later: warned again
    _trajectory(bridge, rig.now_s + skew_s, rig.now_s)
    assert len([t for _, t in bridge.events if 'header stamp' in t]) == 2


def test_a_stamp_near_now_is_not_warned(rig):
    _trajectory(rig.bridge, rig.now_s + 0.05, rig.now_s)
    rig.cycle()
    assert rig.bridge.counts['stamps_skewed'] == 0


def test_a_sync_half_answered_gives_no_joint_state_until_all_have_answered(rig):
    """A joint state is one SYNC's set: while the last SYNC's answers are still coming
    in (a slow emulator, a loaded bus) nothing newer is published, then that SYNC's
    whole set; the old rule published the latest of each joint, half of one SYNC and
    half of the one before (sync_echo -1), and skipped the SYNC's own set after it
    (the vcan VM's back-to-back test caught it)."""
    bridge = rig.bridge
    rig.cycle()
    taken = bridge.joint_states_since(-float('inf'))[-1]
    half_sync = bridge.last_sync
    nodes = PROTOCOL.servo_node_ids
    for node in nodes[:4]:
        rig.inject(PROTOCOL.feedback_frame(node, 0.1, 0.0, 0.0, proto.ModuleState.ENABLED,
                                           half_sync))
    rig.now_s += PERIOD_S
    bridge.step(rig.now_s)                    # reads the half; sends the next SYNC
    waiting = bridge.joint_states_since(taken.stamp_s)
    assert all(s.sync_echo != -1 for s in waiting), [s.sync_echo for s in waiting]
    assert half_sync not in [s.sync_echo for s in waiting]
    for node in nodes[4:]:
        rig.inject(PROTOCOL.feedback_frame(node, 0.1, 0.0, 0.0, proto.ModuleState.ENABLED,
                                           half_sync))
    rig.now_s += PERIOD_S
    bridge.step(rig.now_s)
    since = waiting[-1].stamp_s if waiting else taken.stamp_s
    complete = bridge.joint_states_since(since)
    assert [s.sync_echo for s in complete] == [half_sync]
    assert list(complete[0].positions) == pytest.approx([0.1] * len(nodes))
