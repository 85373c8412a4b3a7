"""Random frames into the bridge's receive path: nothing escapes, everything is counted."""
import time

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from snake_description.description import load_description
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeCore
from snake_hw_bridge.core.loopback import virtual_config

DESCRIPTION = load_description()
PROTOCOL = proto.Protocol.for_description(DESCRIPTION)
KNOWN_IDS = sorted({m.frame_id for m in PROTOCOL.used_messages()})

frames = st.builds(
    lambda ident, extended, payload, error, remote: can.Message(
        arbitration_id=ident if extended else ident & 0x7FF, is_extended_id=extended,
        data=None if remote else payload, dlc=len(payload) if remote else None,
        is_error_frame=error, is_remote_frame=remote and not error),
    ident=st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x1FFFFFFF)),
    extended=st.booleans(),
    payload=st.binary(min_size=0, max_size=8),
    error=st.booleans(), remote=st.booleans())

COUNTERS = tuple(f'rx_{k.value}' for k in proto.FrameErrorKind)


@pytest.fixture(scope='module')
def bridge():
    core = BridgeCore.open(virtual_config(), DESCRIPTION)
    yield core
    core.close()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(frames, min_size=1, max_size=6))
def test_random_frames_are_decoded_or_counted(bridge, batch):
    received, bucketed = _accounted(bridge)
    for frame in batch:
        bridge.rx.on_message_received(frame)     # as the Notifier thread would
    bridge.step(time.monotonic())                # raises nothing
    assert _accounted(bridge) == (received + len(batch), bucketed + len(batch))
    bridge.diagnostics(time.monotonic())


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_decoder_returns_a_record_or_raises_frame_error(ident, payload):
    msg = can.Message(arbitration_id=ident, is_extended_id=False, data=payload)
    try:
        record = PROTOCOL.decode(msg)
    except proto.FrameError as exc:
        assert isinstance(exc.kind, proto.FrameErrorKind)
    else:
        assert ident in KNOWN_IDS and len(payload) == \
            PROTOCOL.db.get_message_by_frame_id(ident).length
        assert type(record).__name__ in {'Feedback', 'Status', 'Setpoints', 'Sync', 'Heartbeat',
                                         'Enable', 'Estop'}


def _accounted(bridge) -> tuple[int, int]:
    """(frames received, frames put in exactly one bucket: valid, refused by kind, error)."""
    buckets = bridge.counts['rx_valid'] + sum(bridge.counts[c] for c in COUNTERS) \
        + bridge.health.error_frames
    return bridge.counts['rx_frames'], buckets
