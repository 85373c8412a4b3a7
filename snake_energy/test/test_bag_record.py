"""The installed ``record`` executable, stopped by a signal while a publisher in
this test process keeps publishing; the bag is read back with rosbags.

What "no loss" means here: every message published before the signal is in
the bag, in order and without gaps, starting with the first message published
after the recorder's subscription matched.  Messages published after the
signal are recorded while the 0.25 s drain lasts, and not after.
"""
from __future__ import annotations

import re
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosbags.interfaces import QosDurability, QosReliability

from snake_description.interface import DIAGNOSTICS_TOPIC, JOINT_STATES_TOPIC
from snake_energy.bags import BagReader, make_qos, recording_qos, subscription_matches

PUBLISH_PERIOD_S = 0.005
SENT_BEFORE_STOP = 150


def _read_back(bag_path):
    """{topic: [(log time ns, decoded message)]} of the whole bag."""
    messages: dict = {}
    with BagReader(bag_path) as bag:
        for raw in bag.raw_messages():
            messages.setdefault(raw.topic, []).append((raw.log_time_ns, bag.decode(raw)))
        return messages, bag.storage


@pytest.mark.slow
@pytest.mark.parametrize('stop_signal', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_recorder_stopped_mid_recording_keeps_every_message(ros_node, start_recording, tmp_path,
                                                            stop_signal):
    bag_path = tmp_path / 'bag'
    recording = start_recording(
        bag_path, '--topics', JOINT_STATES_TOPIC, DIAGNOSTICS_TOPIC,
        ready=rf'recording {JOINT_STATES_TOPIC} \[sensor_msgs/msg/JointState, reliable')
    recorder = recording.recorder
    # A publisher that appears only after the recorder started: found by the graph poll.
    diag_pub = ros_node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, recording.qos)
    recorder.wait_for_output(rf'recording {DIAGNOSTICS_TOPIC} ', timeout=20)
    assert ros_node.wait_for_match(diag_pub, 10)

    sent = []

    def publish():
        k = len(sent)
        stamp = ros_node.get_clock().now().to_msg()
        recording.publish_numbered(k, ['joint_1'], stamp)
        if k % 10 == 0:
            diag = DiagnosticArray(status=[DiagnosticStatus(name='probe', message=str(k))])
            diag.header.stamp = stamp
            diag_pub.publish(diag)
        sent.append(k)

    timer = ros_node.create_timer(PUBLISH_PERIOD_S, publish)
    assert ros_node.spin_until(lambda: len(sent) >= SENT_BEFORE_STOP, 30)
    recorder.proc.send_signal(stop_signal)
    sent_before_signal = len(sent)
    # Keep publishing until the recorder has exited.
    assert ros_node.spin_until(lambda: recorder.proc.poll() is not None, 20), recorder.output()
    ros_node.destroy_timer(timer)
    assert recorder.proc.returncode == 0, recorder.output()

    messages, storage = _read_back(bag_path)
    assert storage == 'mcap'
    positions = [int(m.position[0]) for _, m in messages[JOINT_STATES_TOPIC]]
    assert positions == list(range(len(positions)))   # from the first, in order, no gaps
    assert sent_before_signal <= len(positions) <= len(sent)
    diag_numbers = [int(m.status[0].message) for _, m in messages[DIAGNOSTICS_TOPIC]]
    assert diag_numbers == list(range(0, 10 * len(diag_numbers), 10))
    assert len(diag_numbers) >= (sent_before_signal + 9) // 10
    # Stamped with the receive time: never before the publisher's stamp, in order.
    for log_ns, msg in messages[JOINT_STATES_TOPIC]:
        assert log_ns >= msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    log_times = [log_ns for log_ns, _ in messages[JOINT_STATES_TOPIC]]
    assert log_times == sorted(log_times)
    summary = recorder.wait_for_output(r'record: wrote (\d+) messages .*\n', timeout=5).group(0)
    assert f'{JOINT_STATES_TOPIC} {len(positions)}' in summary
    assert f'{DIAGNOSTICS_TOPIC} {len(diag_numbers)}' in summary


def test_recorder_duration_sqlite3_and_missing_topics(launch_node, tmp_path):
    """--duration stops on its own; a topic never published is named; the bag opens."""
    bag_path = tmp_path / 'timed'
    recorder = launch_node('snake_energy', 'record', '--output', str(bag_path), '--storage',
                           'sqlite3', '--duration', '0.5', '--topics', '/never_published')
    assert recorder.wait_exit(30) == 0, recorder.output()
    assert re.search(r'wrote 0 messages .*never published: /never_published',
                     recorder.output())
    messages, storage = _read_back(bag_path)
    assert (messages, storage) == ({}, 'sqlite3')


@pytest.mark.parametrize('args, message', [
    (['--output', '{existing}'], 'exists already'),
    (['--output', '{new}', '--duration', '-1'], 'must be a positive number'),
    (['--output', '{new}', '--topics', 'relative'], 'must be absolute'),
    (['--output', '{new}', '--storage', 'rosbag1'], 'invalid choice'),
], ids=['existing_output', 'negative_duration', 'relative_topic', 'bad_storage'])
def test_recorder_bad_options_exit_2(launch_node, tmp_path, args, message):
    (tmp_path / 'existing').mkdir()
    paths = {'existing': tmp_path / 'existing', 'new': tmp_path / 'new'}
    recorder = launch_node('snake_energy', 'record', *[a.format(**paths) for a in args])
    assert recorder.wait_exit(30) == 2, recorder.output()
    assert message in recorder.output().strip().splitlines()[-1]
    assert not (tmp_path / 'new').exists()
    assert list((tmp_path / 'existing').iterdir()) == []


def _offered(reliability, durability):
    return make_qos(history=1, depth=10, reliability=reliability.value,
                    durability=durability.value, deadline_ns=0, lifespan_ns=0, liveliness=1,
                    liveliness_lease_duration_ns=0)


def test_recording_qos_matches_every_publisher():
    reliable_latched = _offered(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
    best_effort = _offered(QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
    assert recording_qos([reliable_latched]) == (QosReliability.RELIABLE,
                                                 QosDurability.TRANSIENT_LOCAL)
    mixed = recording_qos([reliable_latched, best_effort])
    assert mixed == (QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
    assert subscription_matches(mixed, [reliable_latched, best_effort])
    # A reliable, latched subscription would miss a best-effort volatile newcomer.
    assert not subscription_matches(recording_qos([reliable_latched]), [best_effort])
