"""Bus-load budget of the module protocol, computed from the DBC.

Worst-case length of a classic CAN frame with ``s`` data bytes, stuff bits
included (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems
35, 2007, eq. 1)::

    bits(s) = g + 8*s + 13 + floor((g + 8*s - 1) / 4)

with g = 34 bits exposed to stuffing for an 11-bit id (SOF, id, RTR, IDE, r0,
DLC and the 15-bit CRC) and 13 bits that are never stuffed (CRC delimiter,
ACK slot and delimiter, 7-bit EOF, 3-bit interframe space). Per control cycle
the bridge sends the frames marked ``SnakePerControlCycle`` in the DBC except
the FEEDBACK frames, which each servo module sends back; the cyclic frames
(``GenMsgCycleTime``) load the bus at a fixed rate whatever the control rate.

``python -m snake_hw_bridge.core.bus_load`` prints the Markdown table that
``docs/hardware_bridge.md`` carries (a test keeps the two equal).
"""
from __future__ import annotations

import argparse
import dataclasses
import math

from .protocol import Protocol

STUFFED_HEADER_BITS_STANDARD = 34
STUFFED_HEADER_BITS_EXTENDED = 54
UNSTUFFED_TRAILER_BITS = 13
DEFAULT_LOAD_LIMIT = 0.60      # fraction of the bit rate we allow ourselves
TARGET_RATE_HZ = 250.0         # closed-loop rate the protocol must reach within the limit


def worst_case_frame_bits(n_data_bytes: int, extended_id: bool = False) -> int:
    """Bits on the wire of a classic CAN data frame, worst-case stuffing, with IFS."""
    if not 0 <= n_data_bytes <= 8:
        raise ValueError(f'classic CAN carries 0..8 data bytes, got {n_data_bytes}')
    g = STUFFED_HEADER_BITS_EXTENDED if extended_id else STUFFED_HEADER_BITS_STANDARD
    stuffed = g + 8 * n_data_bytes
    return stuffed + UNSTUFFED_TRAILER_BITS + (stuffed - 1) // 4


@dataclasses.dataclass(frozen=True)
class FrameLoad:
    name: str
    data_bytes: int
    bits: int            # worst case, one frame
    count: int           # frames of this kind (per cycle, or per period)
    period_s: float      # 0 for per-control-cycle frames


@dataclasses.dataclass(frozen=True)
class BusLoadBudget:
    bitrate_bps: int
    control_rate_hz: float
    load_limit: float
    per_cycle: tuple[FrameLoad, ...]
    cyclic: tuple[FrameLoad, ...]

    @property
    def frames_per_cycle(self) -> int:
        return sum(f.count for f in self.per_cycle)

    @property
    def bits_per_cycle(self) -> int:
        return sum(f.bits * f.count for f in self.per_cycle)

    @property
    def background_bps(self) -> float:
        """bit/s of the cyclic frames (heartbeat, status)."""
        return sum(f.bits * f.count / f.period_s for f in self.cyclic)

    def load_at(self, rate_hz: float) -> float:
        """Fraction of the bit rate used at a control rate (Hz)."""
        return (self.bits_per_cycle * rate_hz + self.background_bps) / self.bitrate_bps

    @property
    def load(self) -> float:
        return self.load_at(self.control_rate_hz)

    @property
    def max_rate_hz(self) -> int:
        """Highest whole control rate (Hz) whose load stays within ``load_limit``."""
        return math.floor((self.load_limit * self.bitrate_bps - self.background_bps)
                          / self.bits_per_cycle)


def budget(protocol: Protocol, control_rate_hz: float, bitrate_bps: int,
           load_limit: float = DEFAULT_LOAD_LIMIT) -> BusLoadBudget:
    """The budget for the robot ``protocol`` was built for (its servo modules)."""
    attribute = 'SnakePerControlCycle'
    per_cycle, cyclic = {}, {}
    for message in protocol.used_messages():
        kind = _kind(message.name)
        bits = worst_case_frame_bits(message.length, message.is_extended_frame)
        marked = attribute in message.dbc.attributes and message.dbc.attributes[attribute].value
        if marked:
            _add(per_cycle, kind, message.length, bits, 0.0)
        elif message.cycle_time:
            _add(cyclic, kind, message.length, bits, message.cycle_time / 1000.0)
    return BusLoadBudget(bitrate_bps, control_rate_hz, load_limit,
                         tuple(per_cycle.values()), tuple(cyclic.values()))


def _kind(name: str) -> str:
    """FEEDBACK_3 -> FEEDBACK_n, SETPOINT_J1_J2 -> SETPOINT_Jj_Jk."""
    if name.startswith('SETPOINT_'):
        return 'SETPOINT_Jj_Jk'
    head, _, tail = name.rpartition('_')
    return f'{head}_n' if tail.isdigit() else name


def _add(table: dict, kind: str, length: int, bits: int, period_s: float) -> None:
    old = table.get(kind)
    if old is not None and (old.bits, old.period_s) != (bits, period_s):
        raise ValueError(f'{kind}: frames of one kind differ in length or period')
    table[kind] = FrameLoad(kind, length, bits, (old.count if old else 0) + 1, period_s)


def markdown_table(b: BusLoadBudget) -> str:
    """The budget as the Markdown table of docs/hardware_bridge.md."""
    rows = ['| frame | data bytes | worst-case bits | frames | when | bit/s at '
            f'{b.control_rate_hz:g} Hz |', '|---|---:|---:|---:|---|---:|']
    for f in b.per_cycle:
        rows.append(f'| {f.name} | {f.data_bytes} | {f.bits} | {f.count} | every cycle | '
                    f'{f.bits * f.count * b.control_rate_hz:.0f} |')
    for f in b.cyclic:
        rows.append(f'| {f.name} | {f.data_bytes} | {f.bits} | {f.count} | every '
                    f'{f.period_s * 1000:g} ms | {f.bits * f.count / f.period_s:.0f} |')
    rows += [
        f'| **per control cycle** | | **{b.bits_per_cycle}** | **{b.frames_per_cycle}** | | |',
        f'| **load at {b.control_rate_hz:g} Hz, {b.bitrate_bps / 1e6:g} Mbit/s** | | | | | '
        f'**{100 * b.load:.1f} %** |',
        f'| **highest rate at <= {100 * b.load_limit:.0f} % load** | | | | | '
        f'**{b.max_rate_hz} Hz** |',
    ]
    return '\n'.join(rows)


def with_setpoint_frames(b: BusLoadBudget, name: str, data_bytes: int, count: int) -> BusLoadBudget:
    """The same budget with the SETPOINT frames replaced by ``count`` others."""
    frame = FrameLoad(name, data_bytes, worst_case_frame_bits(data_bytes), count, 0.0)
    per_cycle = tuple(frame if f.name == 'SETPOINT_Jj_Jk' else f for f in b.per_cycle)
    return dataclasses.replace(b, per_cycle=per_cycle)


def setpoint_alternatives(b: BusLoadBudget, n_servos: int) -> list[tuple[str, BusLoadBudget]]:
    """Ways to carry the setpoints, for the "shared frames?" decision."""
    return [
        ('one 8-byte frame per module (MIT-style: position, velocity, kp, kd, torque)',
         with_setpoint_frames(b, 'SETPOINT_n', 8, n_servos)),
        ('one 4-byte frame per module (position, velocity)',
         with_setpoint_frames(b, 'SETPOINT_n', 4, n_servos)),
        ('two joints per 8-byte frame (position, velocity) **chosen**', b),
        ('four joints per 8-byte frame (position only)',
         with_setpoint_frames(b, 'SETPOINT_4J', 8, math.ceil(n_servos / 4))),
    ]


def alternatives_table(b: BusLoadBudget, n_servos: int, target_hz: float = TARGET_RATE_HZ) -> str:
    rows = [f'| setpoint layout | frames per cycle | bits per cycle | load at {target_hz:g} Hz | '
            f'highest rate at <= {100 * b.load_limit:.0f} % |', '|---|---:|---:|---:|---:|']
    for label, alt in setpoint_alternatives(b, n_servos):
        rows.append(f'| {label} | {alt.frames_per_cycle} | {alt.bits_per_cycle} | '
                    f'{100 * alt.load_at(target_hz):.1f} % | {alt.max_rate_hz} Hz |')
    return '\n'.join(rows)


def markdown(b: BusLoadBudget, n_servos: int) -> str:
    """Both tables, as docs/hardware_bridge.md carries them."""
    return markdown_table(b) + '\n\n' + alternatives_table(b, n_servos)


def main(argv=None) -> int:
    from snake_description.description import load_description
    parser = argparse.ArgumentParser(description='Print the bus-load budget from the DBC.')
    parser.add_argument('--rate', type=float, default=200.0, help='control rate, Hz')
    parser.add_argument('--bitrate', type=int, default=None, help='bit/s (default: description)')
    args = parser.parse_args(argv)
    description = load_description()
    protocol = Protocol.for_description(description)
    b = budget(protocol, args.rate, args.bitrate or description.can.bitrate)
    print(markdown(b, len(protocol.servo_node_ids)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
