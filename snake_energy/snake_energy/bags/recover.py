"""Read what a killed recorder left behind, and repair the bag (ROS-free).

A recorder stopped by SIGKILL, the OOM killer or a power cut leaves a bag
directory without ``metadata.yaml``, and an MCAP storage file without its
summary and footer (the last chunk possibly torn), or a sqlite3 database
whose last transaction was never committed (a hot ``-journal`` beside it).
``BagWriter`` flushes a CRC-checked chunk (MCAP) or commits (sqlite3) at
least every ``FLUSH_PERIOD_S``, so such a bag holds everything but the last
fraction of a second; this module gets it back:

* :func:`salvage` reads an unfinished storage file and writes a complete
  bag (storage file + ``metadata.yaml``) with rosbags' ``Writer``;
* :func:`recover_bag` does that in place (``record --recover BAG``), keeping
  the original storage file as ``<file>.orig``;
* :class:`snake_energy.bags.BagReader` salvages into a temporary directory when
  it is given an unfinished bag, so ``report`` reads one without changing it.

What the library cannot do, written here: rosbags' MCAP reader needs the
footer (``File end magic is invalid`` without it) and raises on the first
truncated record, so the MCAP file is scanned record by record below, each
chunk checked against its CRC and size (rosbags' own ``decompress``), and the
scan stops at the torn tail. sqlite3 needs no scan: rolling the hot journal
back (sqlite does that on the first read-write open) leaves the committed
transactions, which rosbags' reader reads.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import sqlite3
from io import BytesIO
from pathlib import Path
from typing import Iterator

from rosbags.rosbag2 import ReaderError, Writer, WriterError
from rosbags.rosbag2.reader import Reader
from rosbags.rosbag2.storage_mcap import decompress, get_qos, read_bytes, read_exact, read_string

from .reader import TYPESTORE, BagError, _one_line
from .writer import STORAGES

MCAP_MAGIC = b'\x89MCAP0\r\n'
STORAGE_SUFFIXES = {'.mcap': 'mcap', '.db3': 'sqlite3'}
ORIGINAL_SUFFIX = '.orig'
# rosbag2's MCAP files carry no type hash; rosbags' Writer wants one. Types outside
# the Jazzy typestore (never recorded by our recorder) get this placeholder.
UNKNOWN_TYPE_HASH = 'RIHS01_' + '0' * 64

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END, _OP_FOOTER = \
    0x03, 0x04, 0x05, 0x06, 0x0F, 0x02


@dataclasses.dataclass
class Recovery:
    """What was recovered from one storage file. Times in ns since the epoch."""
    source: Path                        # the storage file read
    storage: str                        # 'mcap' or 'sqlite3'
    messages: dict                      # topic -> messages recovered
    start_ns: int | None = None         # log time of the first message recovered
    end_ns: int | None = None           # log time of the last one
    chunks: int = 0                     # MCAP chunks recovered
    bad_chunks: int = 0                 # MCAP chunks skipped: CRC or size mismatch
    unchecked_chunks: int = 0           # MCAP chunks without a CRC (written before CRCs)
    discarded_bytes: int = 0            # the torn tail and skipped chunks
    rolled_back_journal: bool = False   # sqlite3: a hot journal was rolled back

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())

    @property
    def span_s(self) -> float:
        """s from the first message recovered to the last (0 for fewer than 2)."""
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9

    def summary(self) -> str:
        """One line: messages per topic, time span, what was discarded."""
        topics = ', '.join(f'{t} {n}' for t, n in self.messages.items()) or 'no topics'
        text = (f'recovered {self.message_count} messages over {self.span_s:.2f} s from '
                f'{self.source.name} ({self.storage}): {topics}')
        if self.storage == 'mcap':
            text += f'; {self.chunks} chunks'
            if self.bad_chunks:
                text += f', {self.bad_chunks} skipped (CRC or size mismatch)'
            if self.unchecked_chunks:
                text += f', {self.unchecked_chunks} without CRC'
            text += f'; {self.discarded_bytes} bytes at the end discarded (torn or unfinished)'
        elif self.rolled_back_journal:
            text += '; the uncommitted last transaction was rolled back'
        return text

    def as_dict(self) -> dict:
        return {'source': str(self.source), 'storage': self.storage,
                'messages': dict(self.messages), 'start_ns': self.start_ns,
                'end_ns': self.end_ns, 'span_s': self.span_s, 'chunks': self.chunks,
                'bad_chunks': self.bad_chunks, 'discarded_bytes': self.discarded_bytes,
                'rolled_back_journal': self.rolled_back_journal}


@dataclasses.dataclass(frozen=True)
class _Topic:
    name: str
    msgtype: str
    msgdef: str
    digest: str
    serialization_format: str
    offered_qos: list


def storage_file(bag: Path) -> Path:
    """The one storage file of a bag directory (or ``bag`` itself if it is one)."""
    if bag.is_file():
        if bag.suffix not in STORAGE_SUFFIXES:
            raise BagError(f'{bag}: not a rosbag2 storage file (.mcap or .db3)')
        return bag
    if not bag.is_dir():
        raise BagError(f'{bag}: no such file or directory')
    files = sorted(p for p in bag.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file())
    if len(files) != 1:
        raise BagError(f'{bag}: expected one .mcap or .db3 storage file, found '
                       f'{len(files)}' + (f' ({", ".join(p.name for p in files)})' if files
                                          else ''))
    return files[0]


def needs_recovery(bag: Path) -> bool:
    """True for a bag a recorder did not close: a directory with a storage file but no
    metadata.yaml, or an MCAP file without its footer (end magic)."""
    if bag.is_dir():
        if (bag / 'metadata.yaml').is_file():
            return False
        return any(p.suffix in STORAGE_SUFFIXES for p in bag.iterdir())
    if bag.suffix == '.mcap' and bag.is_file():
        with bag.open('rb') as f:
            size = f.seek(0, os.SEEK_END)
            if size < 2 * len(MCAP_MAGIC):
                return True
            f.seek(size - len(MCAP_MAGIC))
            return f.read() != MCAP_MAGIC
    return False


# -- MCAP: the chunk-by-chunk scan --------------------------------------------------------
class _McapScan:
    """Schemas, channels and messages of an MCAP data section, complete chunks only.

    Iterating yields (channel id, log time ns, data); ``topics`` maps channel ids
    to what ``Writer.add_connection`` needs, filled as channel records are met
    (rosbags writes them into the first chunk, before any message).
    """

    def __init__(self, path: Path, recovery: Recovery):
        self.path = path
        self.recovery = recovery
        self.schemas: dict[int, tuple[str, str, str]] = {}   # id -> (name, encoding, data)
        self.topics: dict[int, _Topic] = {}

    def __iter__(self) -> Iterator[tuple[int, int, bytes]]:
        with self.path.open('rb') as f:
            size = f.seek(0, os.SEEK_END)
            f.seek(0)
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{self.path}: not an MCAP file (no start magic); '
                               f'{size} bytes' + (' (empty: nothing reached the disk)'
                                                  if size == 0 else ''))
            end = len(MCAP_MAGIC)
            while True:
                start = f.tell()
                head = f.read(9)
                if len(head) < 9:
                    break
                opcode, length = head[0], int.from_bytes(head[1:], 'little')
                if opcode == 0 or start + 9 + length > size:
                    break                          # torn (or garbage) tail
                body = f.read(length)
                if opcode in (_OP_DATA_END, _OP_FOOTER):
                    end = size                     # a finished file: the summary follows
                    break
                if opcode == _OP_CHUNK:
                    records = self._chunk_records(body)
                    if records is None:
                        self.recovery.bad_chunks += 1
                        self.recovery.discarded_bytes += 9 + length
                    else:
                        self.recovery.chunks += 1
                        yield from self._records(records)
                else:
                    yield from self._records(bytes([opcode]) + head[1:] + body)
                end = f.tell()
            self.recovery.discarded_bytes += size - end

    def _chunk_records(self, body: bytes) -> bytes | None:
        """The records of a chunk, or None if its size or CRC does not check out."""
        rec = BytesIO(body)
        try:
            uncompressed_size = int.from_bytes(read_exact(rec, 24)[16:], 'little')
            crc = int.from_bytes(read_exact(rec, 4), 'little')
            compression = read_string(rec)
            compressed_size = int.from_bytes(read_exact(rec, 8), 'little')
            data = read_exact(rec, compressed_size)
            if not crc:
                self.recovery.unchecked_chunks += 1
            return decompress(data, compression, uncompressed_size, crc)
        except (ReaderError, UnicodeDecodeError, ValueError, RuntimeError):
            return None

    def _records(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        bio = BytesIO(data)
        while bio.tell() < len(data):
            opcode = bio.read(1)[0]
            rec = BytesIO(read_exact(bio, int.from_bytes(read_exact(bio, 8), 'little')))
            if opcode == _OP_SCHEMA:
                key = int.from_bytes(rec.read(2), 'little')
                self.schemas[key] = (read_string(rec), read_string(rec), read_string(rec))
            elif opcode == _OP_CHANNEL:
                key = int.from_bytes(rec.read(2), 'little')
                schema = self.schemas.get(int.from_bytes(rec.read(2), 'little'))
                topic, encoding, metadata = read_string(rec), read_string(rec), read_bytes(rec)
                if schema is not None and key not in self.topics:
                    msgtype = schema[0]
                    digest = (TYPESTORE.hash_rihs01(msgtype) if msgtype in TYPESTORE.fielddefs
                              else UNKNOWN_TYPE_HASH)
                    self.topics[key] = _Topic(topic, msgtype, schema[2], digest, encoding,
                                              get_qos(metadata))
            elif opcode == _OP_MESSAGE:
                head = rec.read(22)
                channel = int.from_bytes(head[:2], 'little')
                if channel in self.topics:
                    yield channel, int.from_bytes(head[6:14], 'little'), rec.read()


def _read_mcap(path: Path, recovery: Recovery):
    """(channel id -> _Topic, filled as the scan goes; messages)."""
    scan = _McapScan(path, recovery)
    return scan.topics, iter(scan)


# -- sqlite3 ------------------------------------------------------------------------------
def _read_sqlite3(path: Path, recovery: Recovery):
    """(channel id -> _Topic; messages), after rolling a hot journal back."""
    journal = path.with_name(path.name + '-journal')
    if journal.exists() and journal.stat().st_size:
        # rosbags opens read-only and immutable, which would ignore the journal and read
        # the half-written pages of the last transaction; a read-write open rolls it back.
        try:
            with sqlite3.connect(path) as db:
                db.execute('SELECT count(*) FROM messages').fetchone()
            db.close()
        except sqlite3.Error as err:
            raise BagError(f'{path}: cannot roll back the unfinished transaction: '
                           f'{_one_line(err)}') from err
        recovery.rolled_back_journal = True
    reader = Reader(path)
    reader.open()
    topics = {c.id: _Topic(c.topic, c.msgtype, c.msgdef.data, c.digest or UNKNOWN_TYPE_HASH,
                           c.ext.serialization_format, list(c.ext.offered_qos_profiles))
              for c in reader.connections}

    def messages():
        try:
            for connection, stamp_ns, data in reader.messages():
                yield connection.id, stamp_ns, data
        finally:
            reader.close()
    return topics, messages()


# -- writing the recovered bag ------------------------------------------------------------
def salvage(source: Path, destination: Path) -> Recovery:
    """Read the unfinished storage file ``source`` and write a complete bag directory
    ``destination`` (must not exist) of what could be read; BagError if nothing can."""
    storage = STORAGE_SUFFIXES.get(source.suffix)
    if storage is None:
        raise BagError(f'{source}: not a rosbag2 storage file (.mcap or .db3)')
    recovery = Recovery(source, storage, {})
    writer = Writer(destination, version=9, storage_plugin=STORAGES[storage])
    connections = {}
    try:
        topics, messages = (_read_mcap if storage == 'mcap' else _read_sqlite3)(source, recovery)
        writer.open()
        for channel, stamp_ns, data in messages:
            if channel not in connections:
                topic = topics[channel]
                connections[channel] = writer.add_connection(
                    topic.name, topic.msgtype, msgdef=topic.msgdef, rihs01=topic.digest,
                    serialization_format=topic.serialization_format,
                    offered_qos_profiles=topic.offered_qos)
                recovery.messages[topic.name] = 0
            writer.write(connections[channel], stamp_ns, data)
            recovery.messages[topics[channel].name] += 1
            recovery.start_ns = stamp_ns if recovery.start_ns is None \
                else min(recovery.start_ns, stamp_ns)
            recovery.end_ns = stamp_ns if recovery.end_ns is None \
                else max(recovery.end_ns, stamp_ns)
        # Topics that were subscribed but never got a message stay in the bag.
        for channel, topic in topics.items():
            if channel not in connections:
                connections[channel] = writer.add_connection(
                    topic.name, topic.msgtype, msgdef=topic.msgdef, rihs01=topic.digest,
                    serialization_format=topic.serialization_format,
                    offered_qos_profiles=topic.offered_qos)
                recovery.messages[topic.name] = 0
        writer.close()
    except (ReaderError, WriterError, OSError, sqlite3.Error, UnicodeDecodeError,
            IndexError) as err:
        writer.abort()
        shutil.rmtree(destination, ignore_errors=True)
        raise BagError(f'{source}: cannot recover: {_one_line(err)}') from err
    except BaseException:
        writer.abort()
        shutil.rmtree(destination, ignore_errors=True)
        raise
    return recovery


def recover_bag(bag: str | Path) -> Recovery | None:
    """Repair the bag directory ``bag`` in place; None if it is complete already.

    The recovered storage file takes the original's name, ``metadata.yaml`` is
    written beside it, and the original file is kept as ``<name>.orig`` (delete
    it once the recovered bag is checked). BagError if it cannot be done.
    """
    bag = Path(bag)
    if not bag.is_dir():
        raise BagError(f'{bag}: not a bag directory' if bag.exists()
                       else f'{bag}: no such directory')
    if not needs_recovery(bag):
        if (bag / 'metadata.yaml').is_file():
            return None
        raise BagError(f'{bag}: not a rosbag2 bag (no metadata.yaml, no storage file)')
    source = storage_file(bag)
    work = bag / '.recovering'
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        recovery = salvage(source, work / source.stem)
        produced = work / source.stem / f'{source.stem}{source.suffix}'
        original = source.with_name(source.name + ORIGINAL_SUFFIX)
        os.replace(source, original)
        journal = source.with_name(source.name + '-journal')
        if journal.exists():
            os.replace(journal, original.with_name(original.name + '-journal'))
        os.replace(produced, source)
        os.replace(work / source.stem / 'metadata.yaml', bag / 'metadata.yaml')
    finally:
        shutil.rmtree(work, ignore_errors=True)
    recovery.source = source
    return recovery
