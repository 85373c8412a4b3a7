"""Read rosbag2 bags (MCAP or sqlite3) through one facade, ROS-free.

Shaped like ``rosbags.highlevel.AnyReader``, which it wraps: a context manager,
raw bytes yielded by :meth:`BagReader.raw_messages` and decoded separately by
:meth:`BagReader.decode`, and every low-level error (missing metadata,
unknown storage, corrupt database, bad CDR) raised as :class:`BagError` with a
one-line message.  Bags without embedded type definitions (Humble's sqlite3)
decode with the ROS 2 Jazzy message definitions.  A bag whose recorder was
killed (no metadata.yaml, or an MCAP file without its footer) is salvaged
into a temporary directory first (:mod:`snake_energy.bags.recover`); what was
recovered is :attr:`BagReader.recovery`.
"""
from __future__ import annotations

import dataclasses
import shutil
import sqlite3
import struct
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import TypesysError

# The message definitions of the ROS distribution this project targets; used
# to decode bags that carry none and to write the definitions into new bags.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# A corrupted container makes the parsers below fail in any way their code allows
# (a flipped length byte: UnicodeDecodeError, struct.error, KeyError of a type name,
# IndexError, EOFError): all of them mean "this bag cannot be read".
_LOW_LEVEL_ERRORS = (AnyReaderError, Rosbag1ReaderError, Rosbag2ReaderError, TypesysError,
                     OSError, sqlite3.Error, ValueError, KeyError, IndexError, EOFError,
                     struct.error, OverflowError)
_STORAGE_BY_SUFFIX = {'.mcap': 'mcap', '.db3': 'sqlite3'}
_FILE_SUFFIXES = ('.mcap', '.db3', '.bag')


class BagError(Exception):
    """A bag that cannot be opened, read or decoded; the message is one line."""


@dataclasses.dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: its name, message type and message count."""
    name: str
    msgtype: str
    message_count: int


@dataclasses.dataclass(frozen=True)
class RawMessage:
    """One serialized (CDR) message as stored, with the bag's log time in ns."""
    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


def _one_line(err: BaseException) -> str:
    text = ' '.join(str(part) for part in err.args) if err.args else type(err).__name__
    return ' '.join(text.split())


class BagReader:
    """A bag opened for reading: ``with BagReader(path) as bag: ...``.

    path: a rosbag2 directory (holding metadata.yaml), one rosbag2 storage file
    (``.mcap`` or ``.db3``, read without metadata) or a rosbag1 ``.bag`` file.
    recover: read an unfinished bag (recorder killed) from what it holds, left
    unchanged (:attr:`recovery` says what was read); False: BagError instead.
    """

    def __init__(self, path: str | Path, *, recover: bool = True):
        self.path = Path(path)
        self.recover = recover
        self.recovery = None          # snake_energy.bags.recover.Recovery of a salvaged bag
        self._reader: AnyReader | None = None
        self._salvaged: Path | None = None     # temporary directory of a salvaged bag

    def __enter__(self) -> 'BagReader':
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def open(self) -> None:
        if not self.path.exists():
            raise BagError(f'{self.path}: no such file or directory')
        from . import recover  # imports this module
        if self.recover and recover.needs_recovery(self.path):
            self._salvage(recover)
            return
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'{self.path}: not a rosbag2 bag (no metadata.yaml: not a bag, or '
                           'a recording killed before it could close)')
        if self.path.is_file() and self.path.suffix not in _FILE_SUFFIXES:
            raise BagError(f'{self.path}: not a bag (expected a rosbag2 directory or a '
                           f'{"/".join(_FILE_SUFFIXES)} file)')
        try:
            reader = AnyReader([self.path], default_typestore=TYPESTORE)
            reader.open()
        except _LOW_LEVEL_ERRORS as err:
            raise BagError(f'{self.path}: cannot open bag: {_one_line(err)}') from err
        self._reader = reader

    def _salvage(self, recover) -> None:
        source = recover.storage_file(self.path)
        self._salvaged = Path(tempfile.mkdtemp(prefix='snake-salvaged-bag-'))
        try:
            self.recovery = recover.salvage(source, self._salvaged / 'bag')
            reader = AnyReader([self._salvaged / 'bag'], default_typestore=TYPESTORE)
            reader.open()
        except _LOW_LEVEL_ERRORS as err:
            self.close()
            raise BagError(f'{self.path}: cannot open the recovered bag: '
                           f'{_one_line(err)}') from err
        except BaseException:
            self.close()
            raise
        self._reader = reader

    def close(self) -> None:
        """Close the bag; safe to call twice."""
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()
        salvaged, self._salvaged = self._salvaged, None
        if salvaged is not None:
            shutil.rmtree(salvaged, ignore_errors=True)

    @property
    def _open_reader(self) -> AnyReader:
        if self._reader is None:
            raise BagError(f'{self.path}: bag is not open')
        return self._reader

    @property
    def storage(self) -> str:
        """'mcap', 'sqlite3' (rosbag2) or 'rosbag1'."""
        reader = self._open_reader
        if self.recovery is not None:
            return self.recovery.storage
        if not reader.is2:
            return 'rosbag1'
        # A bag directory lists its files in metadata.yaml; a storage file is its own.
        files = getattr(reader.readers[0].storage, 'files', None) or [{'path': self.path.name}]
        return _STORAGE_BY_SUFFIX.get(Path(files[0]['path']).suffix, 'unknown')

    @property
    def start_ns(self) -> int:
        """Log time of the first message, ns since the epoch."""
        return self._open_reader.start_time

    @property
    def end_ns(self) -> int:
        """Log time just after the last message, ns since the epoch."""
        return self._open_reader.end_time

    @property
    def topics(self) -> dict[str, TopicSummary]:
        """Topic name -> summary, for every topic in the bag."""
        return {name: TopicSummary(name, info.msgtype or '', info.msgcount)
                for name, info in self._open_reader.topics.items()}

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Messages in log-time order, undecoded; ``topics`` None means all."""
        reader = self._open_reader
        wanted = None if topics is None else set(topics)
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        try:
            for connection, log_time_ns, data in reader.messages(connections=connections):
                yield RawMessage(connection.topic, connection.msgtype, log_time_ns, bytes(data))
        except _LOW_LEVEL_ERRORS as err:
            raise BagError(f'{self.path}: cannot read messages: {_one_line(err)}') from err

    def decode(self, message: RawMessage) -> object:
        """The message as a rosbags dataclass (fields named as in the .msg file)."""
        try:
            return self._open_reader.deserialize(message.data, message.msgtype)
        except _LOW_LEVEL_ERRORS + (KeyError,) as err:
            raise BagError(f'{self.path}: cannot decode a {message.msgtype} message on '
                           f'{message.topic}: {_one_line(err)}') from err
