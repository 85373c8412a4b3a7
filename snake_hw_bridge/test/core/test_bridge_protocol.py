"""The DBC and the codec: ids, ranges, round trips, and what the decoder refuses."""
import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_description.description import load_description
from snake_hw_bridge.core import protocol as proto

DESCRIPTION = load_description()
PROTOCOL = proto.Protocol.for_description(DESCRIPTION)
N = DESCRIPTION.n_joints
POSITION = st.floats(-DESCRIPTION.limits.position, DESCRIPTION.limits.position)
VELOCITY = st.floats(-DESCRIPTION.limits.velocity, DESCRIPTION.limits.velocity)


def test_dbc_loads_strictly_and_ids_follow_the_scheme():
    db = proto.load_database()
    assert {m.name: m.frame_id for m in db.messages if '_' not in m.name or 'HEART' in m.name} \
        == {'ESTOP': proto.ESTOP_ID, 'ENABLE': proto.ENABLE_ID, 'SYNC': proto.SYNC_ID,
            'HOST_HEARTBEAT': proto.HEARTBEAT_ID}
    assert [db.get_message_by_name(f'SETPOINT_J{2 * g + 1}_J{2 * g + 2}').frame_id
            for g in range(4)] == list(proto.SETPOINT_IDS)
    for node in DESCRIPTION.can.node_ids:
        assert db.get_message_by_name(f'STATUS_{node}').frame_id == proto.status_id(node)
        assert db.get_message_by_name(f'FEEDBACK_{node}').frame_id == proto.feedback_id(node)
    assert all(not m.is_extended_frame and m.length <= 8 for m in db.messages)
    assert db.get_message_by_name('HOST_HEARTBEAT').cycle_time / 1000 == proto.HEARTBEAT_PERIOD_S
    assert db.get_message_by_name('STATUS_1').cycle_time / 1000 == proto.STATUS_PERIOD_S
    # The state tables of the DBC are the enums of the code.
    states = db.get_message_by_name('FEEDBACK_1').get_signal_by_name('STATE').choices
    assert {int(k): str(v) for k, v in states.items()} == {s.value: s.name for s in proto.ModuleState}
    codes = db.get_message_by_name('STATUS_1').get_signal_by_name('FAULT_CODE').choices
    assert {int(k): str(v) for k, v in codes.items()} == {c.value: c.name for c in proto.FaultCode}


def test_every_signal_has_a_unit_or_a_value_table_and_a_range():
    for message in proto.load_database().messages:
        for signal in message.signals:
            assert signal.minimum is not None and signal.maximum is not None, signal.name
            assert signal.unit or signal.choices or 'COUNTER' in signal.name \
                or signal.name == 'SYNC_ECHO', signal.name


def test_the_dbc_is_installed_and_the_source_copy_is_the_one_loaded():
    assert proto.DBC_PATH.is_file()
    assert proto.DBC_PATH.parent.parent.name == 'snake_hw_bridge'


@settings(max_examples=60, deadline=None)
@given(st.lists(POSITION, min_size=N, max_size=N), st.lists(VELOCITY, min_size=N, max_size=N))
def test_setpoints_round_trip_to_dbc_resolution(q, dq):
    frames = PROTOCOL.setpoint_frames(q, dq)
    assert [f.arbitration_id for f in frames] == list(proto.SETPOINT_IDS)
    joints = {}
    for frame in frames:
        joints.update(PROTOCOL.decode(frame).joints)
    assert sorted(joints) == list(range(1, N + 1))
    np.testing.assert_allclose([joints[j][0] for j in range(1, N + 1)], q, atol=0.5e-4 + 1e-9)
    np.testing.assert_allclose([joints[j][1] for j in range(1, N + 1)], dq, atol=0.5e-3 + 1e-9)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(DESCRIPTION.can.node_ids[:N]), POSITION, VELOCITY,
       st.floats(-DESCRIPTION.limits.torque, DESCRIPTION.limits.torque),
       st.sampled_from(list(proto.ModuleState)), st.integers(0, 255))
def test_feedback_round_trips(node, q, dq, tau, state, echo):
    record = PROTOCOL.decode(PROTOCOL.feedback_frame(node, q, dq, tau, state, echo))
    assert record.node_id == node and record.state is state and record.sync_echo == echo
    assert record.position == pytest.approx(q, abs=0.5e-4 + 1e-9)
    assert record.velocity == pytest.approx(dq, abs=0.5e-3 + 1e-9)
    assert record.torque == pytest.approx(tau, abs=0.5e-3 + 1e-9)


def test_command_frames_round_trip():
    assert PROTOCOL.decode(PROTOCOL.sync_frame(300)) == proto.Sync(300 % 256)
    assert PROTOCOL.decode(PROTOCOL.enable_frame(True)) == proto.Enable(True)
    assert PROTOCOL.decode(PROTOCOL.estop_frame()) == proto.Estop(proto.EstopSource.OPERATOR)
    assert PROTOCOL.decode(PROTOCOL.heartbeat_frame(proto.HostState.ESTOP)) == \
        proto.Heartbeat(proto.HostState.ESTOP)
    status = PROTOCOL.decode(PROTOCOL.status_frame(9, 24.0, 31.5, proto.FaultCode.ENCODER,
                                                   proto.ModuleState.FAULT))
    assert status == proto.Status(9, 24.0, 31.5, proto.FaultCode.ENCODER, proto.ModuleState.FAULT)


@pytest.mark.parametrize('msg, kind', [
    (can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False), 'UNKNOWN_ID'),
    (can.Message(arbitration_id=proto.SYNC_ID, data=bytes(2), is_extended_id=False),
     'WRONG_LENGTH'),
    (can.Message(arbitration_id=proto.SYNC_ID, data=b'', is_extended_id=False), 'WRONG_LENGTH'),
    (can.Message(arbitration_id=proto.ENABLE_ID, data=b'\x07', is_extended_id=False),
     'OUT_OF_RANGE'),
    (can.Message(arbitration_id=proto.SYNC_ID, data=bytes(1), is_extended_id=True), 'BAD_FORMAT'),
    (can.Message(arbitration_id=proto.SYNC_ID, is_remote_frame=True, dlc=1,
                 is_extended_id=False), 'BAD_FORMAT'),
], ids=['unknown', 'long', 'empty', 'bad-enum', 'extended', 'remote'])
def test_decoder_refuses_with_a_reason(msg, kind):
    with pytest.raises(proto.FrameError) as info:
        PROTOCOL.decode(msg)
    assert info.value.kind is proto.FrameErrorKind[kind]


def test_feedback_out_of_the_dbc_range_is_refused():
    frame = PROTOCOL.feedback_frame(1, 0.0, 0.0, 0.0, 255, 0, strict=False)
    with pytest.raises(proto.FrameError, match='STATE') as info:
        PROTOCOL.decode(frame)
    assert info.value.kind is proto.FrameErrorKind.OUT_OF_RANGE
    with pytest.raises(cantools.database.EncodeError):
        PROTOCOL.feedback_frame(1, 4.0, 0.0, 0.0, proto.ModuleState.ENABLED, 0)


def test_description_that_does_not_fit_the_dbc_is_refused():
    with pytest.raises(proto.ProtocolError, match='STATUS_10'):
        proto.Protocol.for_description(DESCRIPTION.with_overrides(n_links=10))
    with pytest.raises(proto.ProtocolError, match='JOINT_1_VELOCITY'):
        proto.Protocol(DESCRIPTION.can.node_ids, N, 1.0, 40.0)
    with pytest.raises(proto.ProtocolError, match='joints'):
        proto.Protocol((1, 2), 3, 1.0, 1.0)


def test_a_shorter_snake_uses_fewer_slots():
    small = DESCRIPTION.with_overrides(n_links=5)
    protocol = proto.Protocol.for_description(small)
    assert protocol.servo_node_ids == (1, 2, 3, 4)
    joints = {}
    for frame in protocol.setpoint_frames([0.1] * 4, [0.0] * 4):
        joints.update(protocol.decode(frame).joints)
    assert sorted(joints) == [1, 2, 3, 4]
