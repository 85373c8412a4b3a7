"""Write serialized messages to a new rosbag2 bag, ROS-free.

A thin layer over ``rosbags.rosbag2.Writer``: topics are added by name and
type (definitions and type hashes from the ROS 2 Jazzy typestore, so readers
need no message packages), messages are written as the CDR bytes received,
and :meth:`BagWriter.close` writes ``metadata.yaml``.  Bag format version 9,
the one ROS 2 Jazzy's rosbag2 writes.

Crash safety: what was written reaches the disk at least every
``flush_period_s`` (:meth:`BagWriter.flush`): MCAP closes the pending chunk,
with a CRC-32 of its records, and fsyncs the file; sqlite3 commits (sqlite
syncs on commit).  A recorder killed before :meth:`close` leaves a bag that
:mod:`snake_energy.bags.recover` reads back to the last flush.
"""
from __future__ import annotations

import os
import sqlite3
import time
from binascii import crc32
from pathlib import Path
from typing import Iterable, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter

from .reader import TYPESTORE, BagError

JAZZY_BAG_VERSION = 9
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
# s: the longest a written message waits before it is on the disk (plus the caller's
# polling period, see BagWriter.flush_if_due).
FLUSH_PERIOD_S = 0.5
# Offset of uncompressed_crc in an MCAP chunk record: opcode 1 + record length 8 +
# message_start_time 8 + message_end_time 8 + uncompressed_size 8.
_CHUNK_CRC_OFFSET = 1 + 8 + 8 + 8 + 8


class _CrcMcapWriter(McapWriter):
    """rosbags' MCAP storage writer, with the chunk CRC filled in.

    rosbags (0.11.9) writes uncompressed_crc = 0 ("not computed", allowed by
    the MCAP spec) and has no option for it, and it closes a chunk only when
    1 MiB has piled up (no size or flush option either; ``close_chunk`` is
    public). A recovery must tell a complete chunk from a torn one, so the
    CRC-32 of the chunk's records is written into the record in place.
    """

    def close_chunk(self) -> None:
        chunk_start = self.bio.tell()
        with self.chunk.bio.getbuffer() as records:
            crc = crc32(records)
        super().close_chunk()
        end = self.bio.tell()
        self.bio.seek(chunk_start + _CHUNK_CRC_OFFSET)
        self.bio.write(crc.to_bytes(4, 'little'))
        self.bio.seek(end)


class _Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapWriter}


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
    flush_period_s: s, flush (to the disk) when the oldest unflushed data is this old,
    checked at every write and :meth:`flush_if_due`; None: only at close.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap', *,
                 version: int = JAZZY_BAG_VERSION, flush_period_s: float | None = FLUSH_PERIOD_S):
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r}; choose one of {sorted(STORAGES)}')
        self.path = Path(path)
        self.storage = storage
        try:
            self._writer = _Writer(self.path, version=version, storage_plugin=STORAGES[storage])
        except WriterError as err:
            raise BagError(f'cannot create bag: {err}') from err
        self.flush_period_s = flush_period_s
        self._connections = {}
        self._counts: dict[str, int] = {}
        self._open = False
        self._unflushed_since: float | None = None   # monotonic s of the oldest unflushed data
        self.flushes = 0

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
        self._mark_unflushed()

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized message of ``topic`` at ``stamp_ns`` (ns since the epoch)."""
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self._counts[topic] += 1
        self._mark_unflushed()
        self.flush_if_due()

    def _mark_unflushed(self) -> None:
        if self._unflushed_since is None:
            self._unflushed_since = time.monotonic()

    def flush_if_due(self) -> bool:
        """Flush if the oldest unflushed data is ``flush_period_s`` old; True if it did.
        Call it periodically (the recorder: every 0.1 s) so that a quiet topic's last
        messages reach the disk too."""
        since = self._unflushed_since
        if (self._open and since is not None and self.flush_period_s is not None
                and time.monotonic() - since >= self.flush_period_s):
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Put everything written so far on the disk: MCAP closes the pending chunk
        (CRC-checked) and fsyncs; sqlite3 commits."""
        storage = self._writer.storage
        if not self._open or storage is None:
            return
        try:
            if isinstance(storage, McapWriter):
                if storage.chunk.bio.tell():
                    storage.close_chunk()
                storage.bio.flush()
                os.fsync(storage.bio.fileno())
            else:
                storage.conn.commit()
        except (OSError, sqlite3.Error) as err:
            raise BagError(f'{self.path}: cannot write: {err}') from err
        self._unflushed_since = None
        self.flushes += 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic, in the order the topics were added."""
        return dict(self._counts)

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml; safe to call twice."""
        if self._open:
            self._open = False
            self._writer.close()
