"""``ros2 run snake_energy record`` (alias ``snake_sim record``): topics to a rosbag2 bag.

    record --output DIR [--topics T ...] [--storage mcap|sqlite3] [--duration S]
    record --recover BAG

Works where rosbag2 is not installed (pip-only machines): subscriptions are
raw (``raw=True``), so every message is stored as the CDR bytes it arrived as,
stamped with its **receive time** (rmw ``received_timestamp``, ns since the
epoch, system clock), as ``ros2 bag record`` does; with ``use_sim_time`` the
receive time on the node clock (``/clock``), as ``ros2 bag record --use-sim-time``.
Topics are looked up in the ROS graph at start-up and every 0.2 s afterwards, so a publisher that comes up
late is still recorded; each topic is subscribed with QoS matched to its
publishers (see :func:`snake_energy.bags.recording_qos`).

SIGINT and SIGTERM stop the recording cleanly: messages already delivered keep
arriving for a short drain (0.25 s) and are written, then the storage is
finished and ``metadata.yaml`` written, then one summary line is printed and
the exit code is 0.  SIGKILL (or a crash, a power cut) leaves a bag without
metadata.yaml, but what was written is on the disk at most ``FLUSH_PERIOD_S``
(+ one ``FLUSH_CHECK_PERIOD_S``) after it arrived: MCAP chunks with CRCs, sqlite3
commits (:class:`snake_energy.bags.BagWriter`).  ``report`` reads such a bag as it
is; ``record --recover BAG`` repairs it in place (``ros2 bag reindex`` for ours).
"""
from __future__ import annotations

import argparse
import functools
import importlib
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from snake_description import interface
from snake_description.cli_types import absolute_topic, positive_number
from snake_description.node_runner import run_node

from .bags import STORAGES, BagError, BagWriter, make_qos, recording_qos, subscription_matches
from .bags.recover import recover_bag
from .bags.writer import FLUSH_PERIOD_S

# The stack's topics, the energy monitor's figures and the gait tuner's results
# (snake_description.interface; a topic nobody publishes is not in the bag).
DEFAULT_TOPICS = (interface.TRAJECTORY_TOPIC, interface.JOINT_STATES_TOPIC,
                  interface.ODOM_TOPIC, interface.MODEL_ODOM_TOPIC, interface.DIAGNOSTICS_TOPIC,
                  *interface.ENERGY_TOPICS, *interface.TUNER_TOPICS,
                  interface.TERRAIN_FRICTION_TOPIC)
GRAPH_POLL_PERIOD_S = 0.2
# After a stop request, keep taking messages until none came for DRAIN_QUIET_S
# (at most DRAIN_S): those the publishers sent before the signal and still in
# transit or queued behind a busy callback are written, not lost. A fixed
# 0.25 s lost the last /odom samples of a demo whose recorder was starved of CPU.
DRAIN_QUIET_S = 0.25
DRAIN_S = 2.0
# Deep enough for 1 kHz bursts while the Python callback is busy writing.
SUBSCRIPTION_DEPTH = 200
# The bag is flushed when its oldest unflushed message is FLUSH_PERIOD_S (0.5 s) old,
# checked at every message and by a timer this often: a quiet topic's last messages
# reach the disk within 0.6 s too.
FLUSH_CHECK_PERIOD_S = 0.1


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name' (ImportError/AttributeError if absent)."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def offered_qos(endpoint_qos):
    """A publisher's rclpy QoS profile as a bag-metadata Qos."""
    return make_qos(
        history=int(endpoint_qos.history), depth=endpoint_qos.depth,
        reliability=int(endpoint_qos.reliability), durability=int(endpoint_qos.durability),
        deadline_ns=endpoint_qos.deadline.nanoseconds,
        lifespan_ns=endpoint_qos.lifespan.nanoseconds,
        liveliness=int(endpoint_qos.liveliness),
        liveliness_lease_duration_ns=endpoint_qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=endpoint_qos.avoid_ros_namespace_conventions)


class Recorder(Node):
    """Subscribes (raw) to the named topics as they appear and writes them to ``bag``."""

    def __init__(self, bag: BagWriter, topics: tuple[str, ...]):
        super().__init__('recorder')
        self._bag = bag
        self.last_message_s = -math.inf    # time.monotonic() of the last message stored
        self.pending = list(dict.fromkeys(topics))
        self._recording = {}   # topic -> [subscription, message class, (reliability, durability)]
        # The graph is polled on the steady clock, /clock or not.
        self.create_timer(GRAPH_POLL_PERIOD_S, self.poll_graph,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(FLUSH_CHECK_PERIOD_S, bag.flush_if_due,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def poll_graph(self):
        """Subscribe to pending topics that now have a publisher; re-subscribe where a
        new publisher's QoS would not match the subscription."""
        types_by_topic = dict(self.get_topic_names_and_types())
        for topic in [t for t in self.pending if t in types_by_topic]:
            offered = self._offered(topic)
            if offered:   # QoS is chosen from the publishers, so wait for one
                self._start(topic, types_by_topic[topic][0], offered)
        for topic, (_, _, policies) in list(self._recording.items()):
            offered = self._offered(topic)
            if offered and not subscription_matches(policies, offered):
                self._subscribe(topic, recording_qos(offered), 'switching to')

    def _offered(self, topic):
        return [offered_qos(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)]

    def _start(self, topic, msgtype, offered):
        self.pending.remove(topic)
        try:
            msg_class = message_class(msgtype)
            self._bag.add_topic(topic, msgtype, offered)
        except (ImportError, AttributeError, ValueError, BagError) as err:
            print(f'record: not recording {topic}: cannot use type {msgtype}: {err}',
                  file=sys.stderr, flush=True)
            return
        self._recording[topic] = [None, msg_class, None]
        self._subscribe(topic, recording_qos(offered), f'recording {topic} [{msgtype},')

    def _subscribe(self, topic, policies, what):
        subscription, msg_class, _ = self._recording[topic]
        if subscription is not None:
            # Messages in transit while the new subscription matches can be lost.
            self.destroy_subscription(subscription)
        reliability, durability = policies
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SUBSCRIPTION_DEPTH,
                         reliability=ReliabilityPolicy(reliability.value),
                         durability=DurabilityPolicy(durability.value))
        self._recording[topic] = [
            self.create_subscription(msg_class, topic, functools.partial(self._store, topic),
                                     qos, raw=True),
            msg_class, policies]
        print(f'record: {what} {reliability.name.lower()}, {durability.name.lower()}'
              + (']' if what.startswith('recording') else f' for {topic}'), flush=True)

    def _store(self, topic, data, message_info):
        clock = self.get_clock()
        if clock.ros_time_is_active:     # use_sim_time: the receive time on /clock
            stamp_ns = clock.now().nanoseconds
        else:
            stamp_ns = message_info.get('received_timestamp') or time.time_ns()
        self._bag.write(topic, stamp_ns, data)
        self.last_message_s = time.monotonic()


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='record', description='Record ROS topics to a rosbag2 bag (rosbags library).')
    parser.add_argument('--output', '-o', default=None,
                        help='bag directory to create (must not exist); required unless --recover')
    parser.add_argument('--topics', nargs='+', type=absolute_topic, default=list(DEFAULT_TOPICS),
                        metavar='TOPIC', help='absolute topic names (default: %(default)s)')
    parser.add_argument('--storage', choices=sorted(STORAGES), default='mcap',
                        help='storage plugin (default: %(default)s)')
    parser.add_argument('--duration', type=positive_number, default=None, metavar='S',
                        help='stop after S seconds (default: until SIGINT/SIGTERM)')
    parser.add_argument('--recover', default=None, metavar='BAG',
                        help='repair the bag directory BAG left by a recorder that was killed '
                             '(no metadata.yaml): keep every complete chunk, write the metadata, '
                             'keep the original storage file as <file>.orig; then exit')
    options = parser.parse_args(argv)
    if options.recover is None and options.output is None:
        parser.error('the following arguments are required: --output/-o')
    return options


def recover_command(bag: str) -> int:
    """``record --recover BAG``: one line saying what was recovered; exit 0, or 2 on error."""
    try:
        recovery = recover_bag(bag)
    except BagError as err:
        print(f'record: error: {err}', file=sys.stderr)
        return 2
    if recovery is None:
        print(f'record: {bag} is complete (metadata.yaml present): nothing to recover')
    else:
        print(f'record: {bag}: {recovery.summary()}; original kept as '
              f'{recovery.source.name}.orig', flush=True)
    return 0


def summary_line(bag: BagWriter, elapsed_s: float, not_seen) -> str:
    counts = ', '.join(f'{topic} {count}' for topic, count in bag.counts.items()) or 'none'
    line = (f'record: wrote {sum(bag.counts.values())} messages in {elapsed_s:.1f} s to '
            f'{bag.path} ({bag.storage}): {counts}')
    return line + (f'; never published: {", ".join(not_seen)}' if not_seen else '')


def main(args=None):
    argv = sys.argv if args is None else ['record', *args]
    options = parse_args(remove_ros_args(argv)[1:])
    if options.recover is not None:
        return recover_command(options.recover)
    try:
        bag = BagWriter(options.output, options.storage, flush_period_s=FLUSH_PERIOD_S)
        bag.open()
    except BagError as err:
        print(f'record: error: {err}', file=sys.stderr)
        return 2

    started = time.monotonic()
    deadline = math.inf if options.duration is None else started + options.duration
    recorders = []

    def make_recorder() -> Recorder:
        node = Recorder(bag, tuple(options.topics))
        recorders.append(node)
        print(f'record: recording to {bag.path} ({bag.storage}); waiting for '
              f'{", ".join(node.pending) or "nothing"}', flush=True)
        node.poll_graph()
        return node

    drain_started = []

    def drained() -> bool:
        """Quiet for DRAIN_QUIET_S since the stop request and since the last message."""
        now = time.monotonic()
        if not drain_started:
            drain_started.append(now)
        last = max([drain_started[0], *(node.last_message_s for node in recorders)])
        return now - last >= DRAIN_QUIET_S

    try:
        # run_node's handlers only request the stop, then messages in transit are
        # still written until the topics go quiet (rclpy's would shut down at once).
        code = run_node(make_recorder, program='record', args=argv,
                        until=lambda: time.monotonic() >= deadline, drain_s=DRAIN_S,
                        drained=drained)
    finally:
        bag.close()
    if code == 0:
        not_seen = recorders[0].pending if recorders else list(options.topics)
        print(summary_line(bag, time.monotonic() - started, not_seen), flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
