"""``ros2 run snake_sim record``: record topics to a rosbag2 bag with rosbags.

    record --output DIR [--topics T ...] [--storage mcap|sqlite3] [--duration S]

Works where rosbag2 is not installed (pip-only machines): subscriptions are
raw (``raw=True``), so every message is stored as the CDR bytes it arrived as,
stamped with its **receive time** (rmw ``received_timestamp``, ns since the
epoch, system clock), as ``ros2 bag record`` does.  Topics are looked up in the
ROS graph at start-up and every 0.2 s afterwards, so a publisher that comes up
late is still recorded; each topic is subscribed with QoS matched to its
publishers (see :func:`snake_sim.bags.recording_qos`).

SIGINT and SIGTERM stop the recording cleanly: messages already delivered keep
arriving for a short drain (0.25 s) and are written, then the storage is
finished and ``metadata.yaml`` written, then one summary line is printed and
the exit code is 0.  Only SIGKILL leaves a bag without metadata.
"""
from __future__ import annotations

import argparse
import functools
import importlib
import math
import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from snake_description import interface

from .bags import STORAGES, BagError, BagWriter, make_qos, recording_qos, subscription_matches
from .cli_types import absolute_topic, positive_number

# The stack's topics and the energy monitor's figures (snake_description.interface).
DEFAULT_TOPICS = (interface.TRAJECTORY_TOPIC, interface.JOINT_STATES_TOPIC,
                  interface.ODOM_TOPIC, interface.DIAGNOSTICS_TOPIC,
                  *interface.ENERGY_TOPICS)
GRAPH_POLL_PERIOD_S = 0.2
# After a stop request, keep taking messages this long: those the publishers
# sent before the signal and still in transit are written, not lost.
DRAIN_S = 0.25
# Deep enough for 1 kHz bursts while the Python callback is busy writing.
SUBSCRIPTION_DEPTH = 200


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
        self.pending = list(dict.fromkeys(topics))
        self._recording = {}   # topic -> [subscription, message class, (reliability, durability)]
        self.create_timer(GRAPH_POLL_PERIOD_S, self.poll_graph)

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
        stamp_ns = message_info.get('received_timestamp') or time.time_ns()
        self._bag.write(topic, stamp_ns, data)


class _StopRequest:
    """Set by SIGINT/SIGTERM; the spin loop polls it."""

    def __init__(self):
        self.signal_name = None

    def __call__(self, signum, _frame):
        self.signal_name = self.signal_name or signal.Signals(signum).name


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='record', description='Record ROS topics to a rosbag2 bag (rosbags library).')
    parser.add_argument('--output', '-o', required=True,
                        help='bag directory to create (must not exist)')
    parser.add_argument('--topics', nargs='+', type=absolute_topic, default=list(DEFAULT_TOPICS),
                        metavar='TOPIC', help='absolute topic names (default: %(default)s)')
    parser.add_argument('--storage', choices=sorted(STORAGES), default='mcap',
                        help='storage plugin (default: %(default)s)')
    parser.add_argument('--duration', type=positive_number, default=None, metavar='S',
                        help='stop after S seconds (default: until SIGINT/SIGTERM)')
    return parser.parse_args(argv)


def summary_line(bag: BagWriter, elapsed_s: float, not_seen) -> str:
    counts = ', '.join(f'{topic} {count}' for topic, count in bag.counts.items()) or 'none'
    line = (f'record: wrote {sum(bag.counts.values())} messages in {elapsed_s:.1f} s to '
            f'{bag.path} ({bag.storage}): {counts}')
    return line + (f'; never published: {", ".join(not_seen)}' if not_seen else '')


def main(args=None):
    argv = sys.argv if args is None else ['record', *args]
    options = parse_args(remove_ros_args(argv)[1:])
    try:
        bag = BagWriter(options.output, options.storage)
        bag.open()
    except BagError as err:
        print(f'record: error: {err}', file=sys.stderr)
        return 2

    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    started = time.monotonic()
    deadline = math.inf if options.duration is None else started + options.duration
    node = None
    try:
        # Our handlers, not rclpy's: rclpy's would shut the context down at
        # once and drop the messages still in transit.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = Recorder(bag, tuple(options.topics))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        print(f'record: recording to {bag.path} ({bag.storage}); waiting for '
              f'{", ".join(node.pending) or "nothing"}', flush=True)
        node.poll_graph()
        while stop.signal_name is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        drain_end = time.monotonic() + DRAIN_S
        while time.monotonic() < drain_end:
            executor.spin_once(timeout_sec=0.05)
        not_seen = node.pending
    finally:
        bag.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    print(summary_line(bag, time.monotonic() - started, not_seen), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
