"""ROS 1 ``.bag``, ROS 2 bag folders and bare ``.db3`` files, read with rosbags' AnyReader
(ROS 2) or its ROS 1 reader (:mod:`logscan.logs.bag1`, which imports no ROS 2 storage).

Sampling wants message times first and payloads only for the chosen messages.
ROS 1 bags carry a time index per connection (chunk position and offset), so
times come from the index and a chosen message is read at its offset (one
decompression per needed chunk when chunks are compressed). SQLite storages are
queried directly: times and row ids first, then only the chosen rows. Other
storages (ROS 2 MCAP storage, per-message compression) are read in one pass.
Payloads are deserialised with the bag's own definitions, or logscan's type
store (ROS 2 Humble plus ``vision_msgs``) for bags that stored none.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Bag1ReaderError
from rosbags.rosbag1.reader import Reader as Bag1Reader
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from logscan.errors import DecodeError, LogReadError
from logscan.logs.bag1 import DefinitionMismatch, Ros1Reader
from logscan.logs.base import (
    RawMessage,
    ReaderBase,
    normalize_msgtype,
    one_line,
    ros1_msgtype,
    topic_role,
)
from logscan.logs.typestore import ros2_typestore
from logscan.records import LogInfo, TopicInfo

#: What rosbags' ROS 1 reader and type system, sqlite3, the bz2/lz4 decompressors and
#: numpy raise on damaged bags (:func:`foreign_errors` adds rosbags' ROS 2 ones).
_ERRORS: tuple[type[BaseException], ...] = (
    Bag1ReaderError,
    DefinitionMismatch,
    TypesysError,
    SerdeError,
    sqlite3.Error,
    OSError,  # bz2 raises OSError on bad data
    RuntimeError,  # lz4 raises RuntimeError on bad data
    EOFError,
    struct.error,
    KeyError,
    IndexError,
    ValueError,
    UnicodeDecodeError,
    OverflowError,
    MemoryError,
    AttributeError,
    TypeError,
    AssertionError,
)
_errors = _ERRORS


def foreign_errors() -> tuple[type[BaseException], ...]:
    """What reading a bag can raise: :data:`_ERRORS`, and AnyReader's, rosbag2's and
    apsw's errors once a ROS 2 bag was opened (only its readers raise them)."""
    return _errors


def _ros2_reader(paths: Sequence[Path]) -> Any:
    """rosbags' AnyReader for a ROS 2 bag, with logscan's type store for bags up to
    Humble, which store no definitions; its errors join :func:`foreign_errors`."""
    global _errors
    import apsw  # rosbags' sqlite3 storage reads through apsw
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag2 import ReaderError

    _errors = (*_ERRORS, AnyReaderError, ReaderError, apsw.Error)
    return AnyReader(paths, default_typestore=ros2_typestore())


class RosbagLog(ReaderBase):
    """A lazy reader of one ROS 1 bag, ROS 2 bag folder or bare ``.db3``."""

    def __init__(self, path: Path | str, parts: Sequence[Path] | None = None) -> None:
        """``parts``: the ``.db3`` files of a split bag folder that lost its ``metadata.yaml``."""
        self.path = Path(path)
        if not self.path.exists():
            raise LogReadError(f"{str(self.path)!r}: no such file or directory")
        self.is_ros1 = self.path.suffix == ".bag"
        self._parts = list(parts or [])
        self._warnings: list[str] = []
        if self.path.is_dir():
            self.format = "ros2-bag"
            if not self._parts and not (self.path / "metadata.yaml").is_file():
                raise LogReadError(
                    f"{str(self.path)!r}: folder without metadata.yaml is not a ROS 2 bag"
                )
        else:
            self.format = "ros1-bag" if self.is_ros1 else "ros2-db3"
        self._reader: Any = None  # Ros1Reader, or rosbags' AnyReader for ROS 2
        self._info: LogInfo | None = None
        self._msgdefs: dict[str, bytes] = {}
        self.indexed = False
        self._dbs: list[sqlite3.Connection] = []
        self._topic_rows: dict[str, tuple[np.ndarray, list[Any]]] = {}

    def open(self) -> None:
        """Open the bag (reads its header, connections and index)."""
        if self._reader is not None:
            return
        if self.path.is_file() and self.path.stat().st_size == 0:
            raise LogReadError(f"{str(self.path)!r}: empty file (0 bytes)")
        # A ROS 1 bag carries every connection's definition (rosbags reads each as .msg
        # text): no default store (building the Noetic one means parsing all its types).
        paths = self._parts or [self.path]
        try:
            reader = Ros1Reader(paths) if self.is_ros1 else _ros2_reader(paths)
            reader.open()
        except MemoryError as err:
            raise LogReadError(
                f"{str(self.path)!r}: not a readable {self.format}: "
                "a record length beyond any plausible size"
            ) from err
        except foreign_errors() as err:
            raise LogReadError(
                f"{str(self.path)!r}: not a readable {self.format}: {one_line(err)}"
            ) from err
        self._reader = reader
        if self._parts:
            names = ", ".join(p.name for p in self._parts)
            self._warnings.append(
                f"{str(self.path)!r}: no metadata.yaml; read {len(self._parts)} split files "
                f"({names}) as one bag"
            )
        try:
            self._setup_index(reader)
        except (sqlite3.Error, AttributeError, OSError):
            self._close_dbs()  # the one-pass path still reads it
            self.indexed = False

    def _setup_index(self, reader: Any) -> None:
        subs = list(reader.readers)
        if self.is_ros1:
            self.indexed = all(isinstance(r, Bag1Reader) and r.bio is not None for r in subs)
            return
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

        storages: list[Any] = []
        for r in subs:
            inner = getattr(r, "storage", None)
            storages.extend(
                [inner] if isinstance(inner, Sqlite3Reader) else getattr(inner, "storages", [None])
            )
        plain = all(getattr(r, "compression_mode", "message") != "message" for r in subs)
        if storages and plain and all(isinstance(st, Sqlite3Reader) for st in storages):
            for st in storages:
                uri = f"file:{Path(st.path).resolve()}?mode=ro&immutable=1"
                self._dbs.append(sqlite3.connect(uri, uri=True, check_same_thread=False))
            self.indexed = True

    def _close_dbs(self) -> None:
        for db in self._dbs:
            db.close()
        self._dbs = []

    def close(self) -> None:
        self._close_dbs()
        self._topic_rows = {}
        if self._reader is not None:
            reader, self._reader = self._reader, None
            reader.close()

    def _r(self) -> Any:
        if self._reader is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        return self._reader

    # -- info ---------------------------------------------------------------
    @property
    def info(self) -> LogInfo:
        """The topic table; for ROS 2 storages built by one pass over the messages."""
        if self._info is None:
            try:
                self._info = self._make_info()
            except foreign_errors() as err:
                raise LogReadError(
                    f"{str(self.path)!r}: unreadable {self.format} index: {one_line(err)}"
                ) from err
        return self._info

    def _topic_times(self) -> dict[str, tuple[int, int | None, int | None]]:
        reader = self._r()
        out: dict[str, list[Any]] = {}
        if self.is_ros1:
            for sub in reader.readers:
                indexes = getattr(sub, "indexes", {})
                for conn in sub.connections:
                    times = [e.time for e in indexes.get(conn.id, [])]
                    self._merge(out, conn.topic, len(times), times)
        elif self._dbs:
            sql = (
                "SELECT t.name, COUNT(*), MIN(m.timestamp), MAX(m.timestamp) "
                "FROM messages m JOIN topics t ON m.topic_id = t.id GROUP BY t.name"
            )
            for db in self._dbs:
                for name, n, lo, hi in db.execute(sql):
                    self._merge(out, name, n, [lo, hi])
        else:
            for conn, t, _ in self._guarded(reader.messages()):
                self._merge(out, conn.topic, 1, [t])
        return {k: (v[0], v[1], v[2]) for k, v in out.items()}

    @staticmethod
    def _merge(out: dict[str, list[Any]], topic: str, n: int, times: list[int]) -> None:
        v = out.setdefault(topic, [0, None, None])
        v[0] += n
        if times:
            lo, hi = min(times), max(times)
            v[1] = lo if v[1] is None else min(v[1], lo)
            v[2] = hi if v[2] is None else max(v[2], hi)

    def _make_info(self) -> LogInfo:
        reader = self._r()
        times = self._topic_times()
        topics = []
        for name, t in sorted(reader.topics.items()):
            msgtype = normalize_msgtype(t.msgtype or "unknown")
            count, lo, hi = times.get(name, (0, None, None))
            enc = "ros1" if self.is_ros1 else "cdr"
            topics.append(TopicInfo(name, msgtype, count, lo, hi, topic_role(name, msgtype), enc))
        warnings = list(self._warnings)
        if self.path.is_dir() and not self._parts:
            from logscan.logs.bag_mcap import count_warnings, read_metadata

            try:
                warnings += count_warnings(self.path, read_metadata(self.path), topics)
            except LogReadError as err:
                warnings.append(str(err))
        starts = [t.start_ns for t in topics if t.start_ns is not None]
        ends = [t.end_ns for t in topics if t.end_ns is not None]
        return LogInfo(
            path=str(self.path),
            format=self.format,
            start_ns=min(starts) if starts else None,
            end_ns=max(ends) if ends else None,
            topics=tuple(topics),
            warnings=tuple(warnings),
        )

    # -- reading ------------------------------------------------------------
    def _guarded(
        self, it: Iterator[tuple[Connection, int, bytes]]
    ) -> Iterator[tuple[Connection, int, bytes]]:
        try:
            yield from it
        except MemoryError as err:
            raise LogReadError(
                f"{str(self.path)!r}: read failed: implausible record length"
            ) from err
        except foreign_errors() as err:
            raise LogReadError(f"{str(self.path)!r}: read failed: {one_line(err)}") from err

    def _connections(self, topics: Iterable[str] | None) -> list[Connection]:
        reader = self._r()
        if topics is None:
            return list(reader.connections)
        wanted = set(topics)
        return [c for c in reader.connections if c.topic in wanted]

    def _schema(self, conn: Connection) -> tuple[str, str, bytes]:
        if self.is_ros1:
            return ros1_msgtype(conn.msgtype), "ros1msg", conn.msgdef.data.encode()
        data = self._msgdefs.get(conn.msgtype)
        if data is None:
            try:
                text, _ = self._r().typestore.generate_msgdef(conn.msgtype, ros_version=2)
            except foreign_errors():  # a type the store cannot describe: no definition to carry
                text = ""
            data = self._msgdefs[conn.msgtype] = text.encode()
        return conn.msgtype, "ros2msg", data

    def _raw(self, conn: Connection, t: int, data: bytes) -> RawMessage:
        if not isinstance(data, bytes | bytearray | memoryview):
            raise LogReadError(
                f"{str(self.path)!r}: {conn.topic} @ {t}: message data is "
                f"{type(data).__name__}, not bytes"
            )
        name, enc, schema = self._schema(conn)
        return RawMessage(
            topic=conn.topic,
            msgtype=normalize_msgtype(conn.msgtype),
            log_time_ns=int(t),
            publish_time_ns=int(t),
            data=bytes(data),
            message_encoding="ros1" if self.is_ros1 else "cdr",
            schema_name=name,
            schema_encoding=enc,
            schema_data=schema,
        )

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        """Undecoded messages of ``topics`` in ``[start_ns, end_ns]`` in time order."""
        conns = self._connections(topics)
        if not conns:
            return
        stop = None if end_ns is None else end_ns + 1
        for conn, t, data in self._guarded(self._r().messages(conns, start=start_ns, stop=stop)):
            yield self._raw(conn, t, data)

    def decode(self, raw: RawMessage) -> Any:
        """Deserialise one payload with the bag's type store."""
        try:
            return self._r().deserialize(raw.data, raw.msgtype)
        except Exception as err:  # deserialisers raise anything on bad bytes
            raise DecodeError(
                f"{str(self.path)!r}: cannot decode {raw.topic!r} message at {raw.log_time_ns}: {err}"
            ) from err

    def _index_rows(self, topic: str) -> tuple[np.ndarray, list[Any]]:
        """Times of a topic in time order and, per message, where to read it."""
        hit = self._topic_rows.get(topic)
        if hit is not None:
            return hit
        conns = self._connections([topic])
        if not conns:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        rows: list[tuple[int, Any]] = []
        if self.is_ros1:
            for conn in conns:
                owner = conn.owner
                rows.extend((e.time, (owner, conn, e)) for e in owner.indexes[conn.id])  # type: ignore[attr-defined]
        else:
            sql = (
                "SELECT m.timestamp, m.id FROM messages m JOIN topics t ON m.topic_id = t.id "
                "WHERE t.name = ? ORDER BY m.timestamp, m.id"
            )
            for k, db in enumerate(self._dbs):
                rows.extend(
                    (int(ts), (k, conns[0], int(rid))) for ts, rid in db.execute(sql, (topic,))
                )
        rows.sort(key=lambda r: r[0])
        out = (np.asarray([r[0] for r in rows], dtype=np.int64), [r[1] for r in rows])
        self._topic_rows[topic] = out
        return out

    def message_times(self, topic: str) -> np.ndarray:
        """Log times of a topic in time order: from the index when there is one, else one pass."""
        if self.indexed:
            try:
                return self._index_rows(topic)[0].copy()
            except foreign_errors() as err:
                raise LogReadError(
                    f"{str(self.path)!r}: unreadable index: {one_line(err)}"
                ) from err
        conns = self._connections([topic])
        if not conns:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        times = [t for _, t, _ in self._guarded(self._r().messages(conns))]
        return np.asarray(times, dtype=np.int64)

    def fetch(
        self, topic: str, indices: Sequence[int]
    ) -> Iterator[tuple[int, RawMessage | LogReadError]]:
        """Yield ``(i, message)`` for positions in ``message_times(topic)``, reading only those.

        A message that cannot be read is yielded as its :class:`LogReadError`.
        """
        wanted = sorted({int(i) for i in indices})
        if not wanted:
            return
        if not self.indexed:
            yield from self._fetch_by_pass(topic, wanted)
            return
        try:
            times, where = self._index_rows(topic)
        except foreign_errors() as err:
            raise LogReadError(f"{str(self.path)!r}: unreadable index: {one_line(err)}") from err
        for i in wanted:
            try:
                if self.is_ros1:
                    owner, conn, entry = where[i]
                    data = self._r().read_indexed(owner, entry)
                else:
                    k, conn, rid = where[i]
                    row = (
                        self._dbs[k]
                        .execute("SELECT data FROM messages WHERE id = ?", (rid,))
                        .fetchone()
                    )
                    if row is None or not isinstance(row[0], bytes | bytearray | memoryview):
                        raise ValueError(f"message row {rid} is missing or not a BLOB")
                    data = bytes(row[0])
                msg: RawMessage | LogReadError = self._raw(conn, int(times[i]), data)
            except foreign_errors() as err:
                msg = LogReadError(
                    f"{str(self.path)!r}: {topic} @ {int(times[i])}: unreadable message: "
                    f"{one_line(err)}"
                )
            yield i, msg

    def _fetch_by_pass(self, topic: str, wanted: list[int]) -> Iterator[tuple[int, RawMessage]]:
        conns = self._connections([topic])
        if not conns:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        k = 0
        for i, (conn, t, data) in enumerate(self._guarded(self._r().messages(conns))):
            if i == wanted[k]:
                yield i, self._raw(conn, t, data)
                k += 1
                if k == len(wanted):
                    return


__all__ = ["RosbagLog", "foreign_errors"]
