"""A recording whose recorder was killed (SIGKILL) or whose file was cut short.

The installed ``record`` runs as its own process, fed by a publisher in this
test process; after N messages were published it is SIGKILLed. What it had
written at least ``FLUSH_PERIOD_S`` (+ one flush check, + delivery) before the
kill must come back, through ``report``'s reader (the bag left as it is) and
through ``record --recover`` (repaired in place), in order and without gaps.
"""
from __future__ import annotations

import json
import os
import signal
import time

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from snake_description.description import load_description
from snake_description.interface import JOINT_STATES_TOPIC
from snake_energy.bags import BagError, BagReader, BagWriter
from snake_energy.bags.recover import ORIGINAL_SUFFIX, needs_recovery, recover_bag, salvage
from snake_energy.report import main as report_main

PUBLISH_PERIOD_S = 0.005
PUBLISHED_BEFORE_KILL = 500          # 2.5 s at 200 Hz
# A message published this long before the kill must be in the bag: the flush period
# (0.5 s) + the recorder's flush check (0.1 s) + delivery; the issue asks for 1 s.
MUST_SURVIVE_S = 1.0
JOINTS = load_description().joint_names
T0_NS = 1_700_000_000 * 10**9


def _positions(bag_path):
    """The first joint's position of every /joint_states message, in log-time order."""
    with BagReader(bag_path) as bag:
        values = [int(bag.decode(raw).position[0])
                  for raw in bag.raw_messages([JOINT_STATES_TOPIC])]
        return values, bag.recovery


@pytest.mark.slow
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkilled_recorder_loses_at_most_the_last_second(ros_node, start_recording, launch_node,
                                                          tmp_path, storage):
    bag_path = tmp_path / 'killed'
    recording = start_recording(bag_path, '--storage', storage, '--topics', JOINT_STATES_TOPIC)
    recorder = recording.recorder
    published = []            # monotonic s at which message k was published

    def publish():
        recording.publish_numbered(len(published), JOINTS, ros_node.get_clock().now().to_msg())
        published.append(time.monotonic())

    timer = ros_node.create_timer(PUBLISH_PERIOD_S, publish)
    assert ros_node.spin_until(lambda: len(published) >= PUBLISHED_BEFORE_KILL, 60)
    os.killpg(recorder.proc.pid, signal.SIGKILL)
    killed = time.monotonic()
    ros_node.destroy_timer(timer)
    assert recorder.wait_exit(10) == -signal.SIGKILL
    must_survive = sum(1 for t in published if t < killed - MUST_SURVIVE_S)
    assert must_survive >= PUBLISHED_BEFORE_KILL // 2
    assert not (bag_path / 'metadata.yaml').exists() and needs_recovery(bag_path)

    # report's reader: the bag as the kill left it, salvaged in a temporary directory.
    untouched = sorted(p.name for p in bag_path.iterdir())
    positions, recovery = _positions(bag_path)
    assert positions == list(range(len(positions)))          # from the first, no gaps
    assert must_survive <= len(positions) <= len(published), (must_survive, len(published))
    assert recovery.messages == {JOINT_STATES_TOPIC: len(positions)}
    assert recovery.span_s > 0 and recovery.storage == storage
    assert sorted(p.name for p in bag_path.iterdir()) == untouched
    print(f'{storage}: published {len(published)}, {must_survive} more than {MUST_SURVIVE_S} s '
          f'before the kill, recovered {len(positions)} '
          f'(lost {len(published) - len(positions)} = '
          f'{(len(published) - len(positions)) * PUBLISH_PERIOD_S:.2f} s); {recovery.summary()}')

    # The report runs on it and says what it recovered.
    out = tmp_path / 'report'
    assert report_main([str(bag_path), '--output', str(out), '--json']) == 0
    data = json.loads((out / 'report.json').read_text())
    assert data['recovery']['messages'] == {JOINT_STATES_TOPIC: len(positions)}
    assert data['warnings'][0].startswith('unfinished bag (recorder killed?): recovered')

    # record --recover repairs it in place; it then opens as a complete bag.
    repair = launch_node('snake_energy', 'record', '--recover', str(bag_path))
    assert repair.wait_exit(60) == 0, repair.output()
    assert f'recovered {len(positions)} messages' in repair.output()
    assert (bag_path / 'metadata.yaml').is_file()
    assert any(p.name.endswith(ORIGINAL_SUFFIX) for p in bag_path.iterdir())
    repaired, recovery = _positions(bag_path)
    assert recovery is None and repaired == positions
    again = launch_node('snake_energy', 'record', '--recover', str(bag_path))
    assert again.wait_exit(60) == 0 and 'nothing to recover' in again.output()


def _write(path, storage, count, flush_every):
    """A bag of ``count`` /joint_states messages flushed every ``flush_every``, left open
    (as a killed recorder leaves it); returns its storage file."""
    writer = BagWriter(path, storage, flush_period_s=None)
    writer.open()
    writer.add_topic(JOINT_STATES_TOPIC, 'sensor_msgs/msg/JointState')
    for k in range(count):
        msg = JointState(name=['joint_1'], position=[float(k)], velocity=[0.0], effort=[0.0])
        writer.write(JOINT_STATES_TOPIC, T0_NS + k * 5_000_000, serialize_message(msg))
        if (k + 1) % flush_every == 0:
            writer.flush()
    return next(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))


def test_truncated_or_damaged_mcap_keeps_every_complete_chunk(tmp_path):
    source = _write(tmp_path / 'full', 'mcap', 1000, flush_every=100)   # 10 chunks
    data = source.read_bytes()
    recovered = salvage(source, tmp_path / 'whole')
    assert (recovered.chunks, recovered.message_count, recovered.discarded_bytes) == (10, 1000, 0)
    # Cut inside a chunk near 3/4 of the file: the chunks before it remain, whole.
    per_chunk = len(data) // 10
    cut = tmp_path / 'cut'
    cut.mkdir()
    (cut / 'cut.mcap').write_bytes(data[:int(7.5 * per_chunk)])
    positions, recovery = _positions(cut)
    assert positions == list(range(len(positions)))
    assert 600 <= len(positions) <= 800 and len(positions) % 100 == 0
    assert recovery.discarded_bytes > 0 and recovery.bad_chunks == 0
    # A chunk whose bytes changed fails its CRC: skipped, the others kept.
    flipped = bytearray(data)
    flipped[int(4.5 * per_chunk)] ^= 0xFF
    broken = tmp_path / 'flipped'
    broken.mkdir()
    (broken / 'flipped.mcap').write_bytes(bytes(flipped))
    positions, recovery = _positions(broken)
    assert recovery.bad_chunks == 1 and len(positions) == 900
    # A lone storage file without its footer opens too (report BAG.mcap).
    positions, recovery = _positions(cut / 'cut.mcap')
    assert recovery is not None and positions == list(range(len(positions)))
    # Nothing on the disk at all: one line, no traceback.
    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'empty.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='nothing reached the disk'):
        _positions(empty)


def test_sqlite3_left_open_keeps_every_commit(tmp_path):
    source = _write(tmp_path / 'open', 'sqlite3', 250, flush_every=100)   # 2 commits
    positions, recovery = _positions(source.parent)
    assert positions == list(range(200)) and recovery.storage == 'sqlite3'


def test_writer_flush_period(tmp_path):
    """flush_period_s 0: every write reaches the disk; a long period: none until due."""
    payload = serialize_message(JointState(name=['joint_1'], position=[1.0]))
    eager = BagWriter(tmp_path / 'eager', 'mcap', flush_period_s=0.0)
    lazy = BagWriter(tmp_path / 'lazy', 'mcap', flush_period_s=3600.0)
    for writer in (eager, lazy):
        writer.open()
        writer.add_topic(JOINT_STATES_TOPIC, 'sensor_msgs/msg/JointState')
        for k in range(3):
            writer.write(JOINT_STATES_TOPIC, T0_NS + k, payload)
    assert eager.flushes == 3 and lazy.flushes == 0 and not lazy.flush_if_due()
    assert salvage(tmp_path / 'eager' / 'eager.mcap', tmp_path / 'copy').chunks == 3
    assert (tmp_path / 'lazy' / 'lazy.mcap').stat().st_size == 0    # all still in memory
    for writer in (eager, lazy):
        writer.close()
    with BagReader(tmp_path / 'lazy') as bag:      # closed: complete, chunk CRCs valid
        assert bag.recovery is None and bag.topics[JOINT_STATES_TOPIC].message_count == 3


def test_recover_refuses_what_is_not_a_bag(tmp_path):
    with pytest.raises(BagError, match='no such directory'):
        recover_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        recover_bag(tmp_path / 'empty')
