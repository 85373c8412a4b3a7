"""Guest side of the SocketCAN round trip (run by test_vcan_runner.py in a VM).

Every frame of the modules' DBC goes through the kernel's vcan0 from one
python-can ``socketcan`` bus to another, while ``candump`` (can-utils, a peer
none of us wrote) logs the bus; the log is decoded with cantools against the
DBC and must give back the values sent. ``cansend`` injects a wrong-length
frame, which the protocol decoder must reject, not crash on. Prints one JSON
line; exit 0 only if everything matched.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import cantools

from snake_description.description import load_description
from snake_hw_bridge.core import protocol

CHANNEL = 'vcan0'
CANDUMP_LINE = re.compile(r'^\((?P<t>[\d.]+)\)\s+\S+\s+(?P<id>[0-9A-F]+)#(?P<data>[0-9A-F]*)$')


def sample_values(message) -> dict:
    """A value inside every signal's range, away from zero (so a lost byte shows)."""
    values = {}
    for signal in message.signals:
        if signal.choices:
            values[signal.name] = list(signal.choices)[-1]
            continue
        low = signal.minimum if signal.minimum is not None else -1.0
        high = signal.maximum if signal.maximum is not None else 1.0
        values[signal.name] = low + 0.3 * (high - low)
    return values


def close(expected: dict, decoded: dict, message) -> bool:
    for signal in message.signals:
        want, got = expected[signal.name], decoded[signal.name]
        if signal.choices:
            if str(got) != str(signal.choices.get(want, want)) and got != want:
                return False
        elif abs(float(got) - float(want)) > abs(signal.scale) * 1.01:
            return False
    return True


def main() -> int:
    db = cantools.database.load_file(str(protocol.DBC_PATH))
    log = Path(tempfile.mkdtemp()) / 'candump.log'
    with log.open('w') as out:
        dump = subprocess.Popen(['candump', '-L', CHANNEL], stdout=out)
    sent, received = {}, {}
    with can.Bus(interface='socketcan', channel=CHANNEL) as tx, \
            can.Bus(interface='socketcan', channel=CHANNEL) as rx:
        time.sleep(0.5)    # candump opens its socket asynchronously; nothing to wait on
        for message in db.messages:
            values = sample_values(message)
            sent[message.frame_id] = (message, values)
            tx.send(can.Message(arbitration_id=message.frame_id, data=message.encode(values),
                                is_extended_id=False))
        subprocess.run(['cansend', CHANNEL, f'{protocol.feedback_id(1):03X}#0102'], check=True)
        deadline = time.monotonic() + 10.0
        wrong_length = None
        while (len(received) < len(sent) or wrong_length is None) \
                and time.monotonic() < deadline:
            frame = rx.recv(timeout=0.5)
            if frame is None:
                continue
            if frame.arbitration_id == protocol.feedback_id(1) and frame.dlc == 2:
                wrong_length = frame
            elif frame.arbitration_id in sent:
                received[frame.arbitration_id] = frame
    time.sleep(0.2)
    dump.terminate()
    dump.wait(5)

    # The bridge's own decoder must classify the injected frame, not crash on it.
    codec = protocol.Protocol.for_description(load_description())
    rejected = None
    if wrong_length is not None:
        try:
            codec.decode(wrong_length)
            rejected = False
        except protocol.FrameError as error:
            rejected = error.kind is protocol.FrameErrorKind.WRONG_LENGTH
    logged = {}
    for line in log.read_text().splitlines():
        match = CANDUMP_LINE.match(line.strip())
        if match:
            logged.setdefault(int(match['id'], 16), bytes.fromhex(match['data']))
    mismatched = [hex(fid) for fid, (message, values) in sent.items()
                  if fid not in received or fid not in logged
                  or not close(values, message.decode(received[fid].data), message)
                  or not close(values, message.decode(logged[fid]), message)]
    summary = {'frames_sent': len(sent), 'received': len(received), 'logged_by_candump': len(logged),
               'mismatched': mismatched, 'wrong_length_rejected': rejected,
               }
    print(json.dumps(summary))
    return 0 if not mismatched and rejected else 1


if __name__ == '__main__':
    sys.exit(main())
