"""Write serialized messages to a new rosbag2 bag, ROS-free.

A thin layer over ``rosbags.rosbag2.Writer``: topics are added by name and
type (definitions and type hashes from the ROS 2 Jazzy typestore, so readers
need no message packages), messages are written as the CDR bytes received,
and :meth:`BagWriter.close` writes ``metadata.yaml`` (the bag is unreadable
without it).  Bag format version 9, the one ROS 2 Jazzy's rosbag2 writes.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from .reader import TYPESTORE, BagError

JAZZY_BAG_VERSION = 9
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


def qos_time(duration_ns: int) -> QosTime:
    """A QoS duration (ns; rmw's infinity included) as metadata sec/nsec."""
    sec, nsec = divmod(int(duration_ns), 1_000_000_000)
    return QosTime(sec, nsec)


def make_qos(*, history: int, depth: int, reliability: int, durability: int,
             deadline_ns: int, lifespan_ns: int, liveliness: int,
             liveliness_lease_duration_ns: int,
             avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A QoS profile for the bag metadata from rmw's enum values (ints)."""
    return Qos(QosHistory(history), int(depth), QosReliability(reliability),
               QosDurability(durability), qos_time(deadline_ns), qos_time(lifespan_ns),
               QosLiveliness(liveliness), qos_time(liveliness_lease_duration_ns),
               bool(avoid_ros_namespace_conventions))


def recording_qos(offered: Sequence[Qos]) -> tuple[QosReliability, QosDurability]:
    """Reliability and durability a recorder should subscribe with to match ``offered``.

    As rosbag2 does: best effort if any publisher is best effort (a reliable
    subscriber would not match it), transient local only if every publisher is
    (to get their latched messages without failing to match volatile ones).
    """
    if any(q.reliability == QosReliability.BEST_EFFORT for q in offered):
        reliability = QosReliability.BEST_EFFORT
    else:
        reliability = QosReliability.RELIABLE
    if offered and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered):
        durability = QosDurability.TRANSIENT_LOCAL
    else:
        durability = QosDurability.VOLATILE
    return reliability, durability


def subscription_matches(policies: tuple[QosReliability, QosDurability],
                         offered: Sequence[Qos]) -> bool:
    """True if a subscription with (reliability, durability) matches every offered QoS.

    A reliable subscription does not match a best-effort publisher, nor a
    transient-local one a volatile publisher.
    """
    reliability, durability = policies
    return not any(
        (reliability == QosReliability.RELIABLE and q.reliability == QosReliability.BEST_EFFORT)
        or (durability == QosDurability.TRANSIENT_LOCAL
            and q.durability == QosDurability.VOLATILE) for q in offered)


class BagWriter:
    """A new bag open for writing: ``with BagWriter(path, 'mcap') as bag: ...``.

    path: the bag directory to create (must not exist).
    storage: 'mcap' (default, as ROS 2 Jazzy) or 'sqlite3'.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap', *,
                 version: int = JAZZY_BAG_VERSION):
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r}; choose one of {sorted(STORAGES)}')
        self.path = Path(path)
        self.storage = storage
        try:
            self._writer = Writer(self.path, version=version, storage_plugin=STORAGES[storage])
        except WriterError as err:
            raise BagError(f'cannot create bag: {err}') from err
        self._connections = {}
        self._counts: dict[str, int] = {}
        self._open = False

    def __enter__(self) -> 'BagWriter':
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def open(self) -> None:
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f'{self.path}: cannot create bag: {err}') from err
        self._open = True

    @staticmethod
    def knows_type(msgtype: str) -> bool:
        """True if ``msgtype`` ('pkg/msg/Name') has a definition to embed in the bag."""
        return msgtype in TYPESTORE.fielddefs

    def add_topic(self, topic: str, msgtype: str, offered_qos: Iterable[Qos] = ()) -> None:
        """Register ``topic`` with one message type; BagError if the type is unknown."""
        if topic in self._connections:
            raise BagError(f'{topic} is already in the bag')
        if not self.knows_type(msgtype):
            raise BagError(f'{topic}: no definition of message type {msgtype}')
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=list(offered_qos))
        except WriterError as err:
            raise BagError(f'{topic}: {err}') from err
        self._counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized message of ``topic`` at ``stamp_ns`` (ns since the epoch)."""
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self._counts[topic] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic, in the order the topics were added."""
        return dict(self._counts)

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml; safe to call twice."""
        if self._open:
            self._open = False
            self._writer.close()
