"""The bus-load budget: the worst-case frame length against an independent bit-level
stuffing count, the budget's figures, and the table in docs/hardware_bridge.md."""
import pathlib
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_description.description import load_description
from snake_hw_bridge.core import bus_load
from snake_hw_bridge.core.protocol import Protocol

DOC = pathlib.Path(__file__).resolve().parents[3] / 'docs' / 'hardware_bridge.md'
DESCRIPTION = load_description()
PROTOCOL = Protocol.for_description(DESCRIPTION)


def crc15(bits):
    """CAN CRC-15 (polynomial 0x4599), bit-serial as in ISO 11898-1."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return crc


def frame_bits_on_wire(identifier: int, data: bytes) -> int:
    """Bits of a standard data frame as transmitted, counting the stuff bits actually
    inserted (a reference written bit by bit, independent of the closed formula)."""
    def bits(value, width):
        return [(value >> (width - 1 - i)) & 1 for i in range(width)]
    head = [0] + bits(identifier, 11) + [0, 0, 0] + bits(len(data), 4)
    for byte in data:
        head += bits(byte, 8)
    stuffed_part = head + bits(crc15(head), 15)
    stuffed, run, last = 0, 0, None
    for bit in stuffed_part:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:            # a complementary bit goes in after five equal bits
            stuffed += 1
            last, run = 1 - bit, 1
    return len(stuffed_part) + stuffed + bus_load.UNSTUFFED_TRAILER_BITS


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_worst_case_formula_bounds_every_real_frame(identifier, data):
    assert frame_bits_on_wire(identifier, data) <= bus_load.worst_case_frame_bits(len(data))


def test_worst_case_formula_values():
    # Davis et al. 2007: 135 bits for 8 bytes, 55 for none (standard ids, with IFS).
    assert bus_load.worst_case_frame_bits(8) == 135
    assert bus_load.worst_case_frame_bits(0) == 55
    assert bus_load.worst_case_frame_bits(8, extended_id=True) == 160
    # Zero data stuffs near the worst case; the bound is tight to within a few bits.
    assert bus_load.worst_case_frame_bits(8) - frame_bits_on_wire(0, bytes(8)) <= 12
    with pytest.raises(ValueError):
        bus_load.worst_case_frame_bits(9)


def test_budget_meets_the_target():
    b = bus_load.budget(PROTOCOL, 200.0, DESCRIPTION.can.bitrate)
    assert b.frames_per_cycle == 4 + 1 + DESCRIPTION.n_joints
    assert b.max_rate_hz >= bus_load.TARGET_RATE_HZ
    assert b.load_at(b.max_rate_hz) <= bus_load.DEFAULT_LOAD_LIMIT < b.load_at(b.max_rate_hz + 1)
    assert b.load_at(bus_load.TARGET_RATE_HZ) <= bus_load.DEFAULT_LOAD_LIMIT
    # Shared setpoint frames are what buys the margin (the decision in the doc).
    alternatives = dict(bus_load.setpoint_alternatives(b, DESCRIPTION.n_joints))
    mit = next(v for k, v in alternatives.items() if k.startswith('one 8-byte'))
    assert mit.bits_per_cycle > b.bits_per_cycle and mit.max_rate_hz < b.max_rate_hz


def test_doc_carries_the_computed_tables():
    text = DOC.read_text()
    match = re.search(r'<!-- bus-load:begin -->\n(.*?)\n<!-- bus-load:end -->', text, re.S)
    assert match, f'{DOC} lacks the bus-load markers'
    b = bus_load.budget(PROTOCOL, 200.0, DESCRIPTION.can.bitrate)
    expected = bus_load.markdown(b, DESCRIPTION.n_joints)
    assert match.group(1).strip() == expected, (
        'docs/hardware_bridge.md is out of date; regenerate the block with '
        '`python -m snake_hw_bridge.core.bus_load`')


def test_cli_prints_the_tables(capsys):
    assert bus_load.main([]) == 0
    assert '**per control cycle**' in capsys.readouterr().out
