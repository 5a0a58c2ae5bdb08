"""MCAP reader that touches as little of the file as the format allows.

With a summary and per-chunk MessageIndex records, ``open`` reads only the
summary and the message indexes (16 bytes per message) and ``fetch`` reads a
chosen message straight from its offset: one ``pread`` for an uncompressed
chunk, otherwise one lazy decompression per needed chunk that stops at the
end of the last message wanted from it. mcap's own
time-window reads decompress and parse every chunk they touch, which for a 2 Hz
read of a 30 Hz camera is nearly the whole file. Without a usable index (no
summary, broken summary, truncated file) the reader falls back to one linear
scan that records every message's location and recovers what is readable.
Decoding uses mcap's decoder factories (ROS 2 CDR, ROS 1, protobuf) and JSON.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from logscan.errors import DecodeError, LogReadError
from logscan.logs.base import RawMessage, ReaderBase, normalize_msgtype, topic_role
from logscan.logs.mcap_records import (
    CHUNK_CACHE,
    FOOTER_LEN,
    MAGIC,
    MSG,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    REC,
    U64,
    Inflater,
    decoder_for,
    parse_record,
)
from logscan.records import LogInfo, TopicInfo


class _IndexUnusable(Exception):
    """The summary/index cannot be trusted; fall back to a linear scan."""


class McapLog(ReaderBase):
    """A lazy, indexed reader of one ``.mcap`` file (any profile)."""

    indexed: bool

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise LogReadError(f"{str(self.path)!r}: not a file")
        self._mm: mmap.mmap | None = None
        self._fh: io.BufferedReader | None = None
        self._info: LogInfo | None = None
        self.indexed = False

    # -- lifecycle ----------------------------------------------------------
    def open(self) -> None:
        """Map the file, read the header and build the per-channel message index."""
        if self._mm is not None:
            return
        size = self.path.stat().st_size
        if size == 0:
            raise LogReadError(f"{str(self.path)!r}: empty file (0 bytes)")
        self._fh = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self._size = size
        if self._mm[:8] != MAGIC:
            self.close()
            raise LogReadError(f"{str(self.path)!r}: not an MCAP file (bad magic bytes)")
        self._warnings: list[str] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunks: list[tuple[int, str, int, int]] = []  # records start, compression, len, usize
        self._cache: OrderedDict[int, Inflater] = OrderedDict()
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._profile = self._read_header()
        try:
            self._index_from_summary()
            self.indexed = True
        except _IndexUnusable as why:
            self._chunks, self._channels, self._schemas = [], {}, {}
            self._linear_scan()
            self.indexed = False
            if str(why) and not self._warnings:  # a truncation warning already says why
                self._warnings.append(f"{str(self.path)!r}: {why}; read by linear scan")
        self._info = self._make_info()

    def close(self) -> None:
        self._cache = OrderedDict()
        if self._mm is not None:
            self._mm.close()
            self._mm = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    @property
    def info(self) -> LogInfo:
        if self._info is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        return self._info

    # -- index building -----------------------------------------------------
    def _record_at(self, pos: int, limit: int) -> tuple[int, int, int]:
        """Return ``(opcode, body_start, body_end)`` of the record at ``pos`` or raise EOFError."""
        if pos + 9 > limit:
            raise EOFError(pos)
        op, length = REC.unpack_from(self._mm_(), pos)
        end = pos + 9 + length
        if end > limit:
            raise EOFError(pos)
        return op, pos + 9, end

    def _mm_(self) -> mmap.mmap:
        if self._mm is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        return self._mm

    def _read_header(self) -> str:
        try:
            op, b0, _ = self._record_at(8, self._size)
        except EOFError:
            raise LogReadError(f"{str(self.path)!r}: truncated MCAP (no header record)") from None
        if op != OP_HEADER:
            raise LogReadError(f"{str(self.path)!r}: MCAP does not start with a header record")
        (n,) = struct.unpack_from("<I", self._mm_(), b0)
        return bytes(self._mm_()[b0 + 4 : b0 + 4 + n]).decode("utf-8", "replace")

    def _index_from_summary(self) -> None:
        mm = self._mm_()
        if self._size < 8 + FOOTER_LEN + 8 or mm[-8:] != MAGIC:
            raise _IndexUnusable("no footer (truncated or still being written)")
        fpos = self._size - 8 - FOOTER_LEN
        op, length = REC.unpack_from(mm, fpos)
        if op != OP_FOOTER or length != 20:
            raise _IndexUnusable("bad footer record")
        (summary_start,) = U64.unpack_from(mm, fpos + 9)
        if summary_start == 0:
            raise _IndexUnusable("")  # no summary written: a plain linear read, no warning
        if not 8 <= summary_start <= fpos:
            raise _IndexUnusable(f"summary offset {summary_start} outside the file")
        chunk_indexes: list[ChunkIndex] = []
        pos = summary_start
        try:
            while pos < fpos:
                op, b0, b1 = self._record_at(pos, fpos)
                if op == OP_SCHEMA:
                    s = parse_record(Schema, mm[b0:b1])
                    self._schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = parse_record(Channel, mm[b0:b1])
                    self._channels[c.id] = c
                elif op == OP_CHUNK_INDEX:
                    chunk_indexes.append(parse_record(ChunkIndex, mm[b0:b1]))
                elif op == OP_STATISTICS:
                    self._stats = parse_record(Statistics, mm[b0:b1])
                pos = b1
        except (EOFError, struct.error, UnicodeDecodeError, ValueError) as err:
            raise _IndexUnusable(f"unreadable summary ({type(err).__name__})") from None
        if not chunk_indexes:
            raise _IndexUnusable("")  # unchunked file: messages are found by one scan
        per_channel: dict[int, list[np.ndarray]] = {}
        for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
            self._add_chunk_from_index(ci, per_channel)
        self._finish_index(per_channel)

    def _add_chunk_from_index(
        self, ci: ChunkIndex, per_channel: dict[int, list[np.ndarray]]
    ) -> None:
        mm = self._mm_()
        if ci.chunk_start_offset + ci.chunk_length > self._size:
            raise _IndexUnusable(f"chunk at {ci.chunk_start_offset} outside the file")
        if not ci.message_index_offsets and ci.uncompressed_size > 0:
            raise _IndexUnusable("")  # valid but unindexed: scan quietly
        op, b0, _ = self._record_at(ci.chunk_start_offset, self._size)
        if op != OP_CHUNK:
            raise _IndexUnusable(f"no chunk record at offset {ci.chunk_start_offset}")
        records_start = self._chunk_records_start(b0)
        chunk_no = len(self._chunks)
        self._chunks.append(
            (records_start, ci.compression, ci.compressed_size, ci.uncompressed_size)
        )
        for cid, offset in ci.message_index_offsets.items():
            if cid not in self._channels:
                raise _IndexUnusable("")  # channels not repeated in the summary: scan quietly
            op, m0, _ = self._record_at(offset, self._size)
            if op != OP_MESSAGE_INDEX:
                raise _IndexUnusable(f"no message index at offset {offset}")
            (n,) = struct.unpack_from("<I", mm, m0 + 2)
            entries = np.frombuffer(mm, dtype="<u8", count=n // 8, offset=m0 + 6).reshape(-1, 2)
            block = np.empty((len(entries), 3), dtype=np.int64)
            block[:, 0] = entries[:, 0]
            block[:, 1] = chunk_no
            block[:, 2] = entries[:, 1]
            per_channel.setdefault(cid, []).append(block)

    def _chunk_records_start(self, body: int) -> int:
        (clen,) = struct.unpack_from("<I", self._mm_(), body + 28)
        return body + 32 + clen + 8

    def _finish_index(self, per_channel: dict[int, list[np.ndarray]]) -> None:
        """Sort each channel's ``(log_time, chunk, offset)`` rows by time, keeping file order on ties."""
        self._index: dict[int, np.ndarray] = {}
        for cid in self._channels:
            blocks = per_channel.get(cid)
            arr = np.concatenate(blocks) if blocks else np.empty((0, 3), dtype=np.int64)
            order = np.lexsort((arr[:, 2], arr[:, 1], arr[:, 0]))
            self._index[cid] = arr[order]

    def _linear_scan(self) -> None:
        """Walk every record once, noting where each message is; recover from truncation."""
        mm = self._mm_()
        rows: dict[int, list[tuple[int, int, int]]] = {}
        pos = 8
        try:
            while pos < self._size:
                op, b0, b1 = self._record_at(pos, self._size)
                if op == OP_CHUNK:
                    (usize,) = U64.unpack_from(mm, b0 + 16)
                    (clen,) = struct.unpack_from("<I", mm, b0 + 28)
                    comp = bytes(mm[b0 + 32 : b0 + 32 + clen]).decode()
                    rstart = b0 + 32 + clen + 8
                    (rlen,) = U64.unpack_from(mm, rstart - 8)
                    chunk_no = len(self._chunks)
                    self._chunks.append((rstart, comp, rlen, usize))
                    data = self._chunk_data(chunk_no)
                    self._scan_records(memoryview(data), 0, len(data), chunk_no, rows)
                elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                    self._scan_records(memoryview(mm), pos, b1, -1, rows)
                elif op in (OP_DATA_END, OP_FOOTER):
                    break
                pos = b1
        except (EOFError, struct.error, ValueError, UnicodeDecodeError) as err:
            count = sum(len(v) for v in rows.values())
            why = "truncated" if isinstance(err, EOFError) else f"corrupt ({err})"
            self._warnings.append(
                f"{str(self.path)!r}: {why} at byte {pos} of {self._size}; recovered {count} messages"
            )
        per_channel = {cid: [np.array(r, dtype=np.int64).reshape(-1, 3)] for cid, r in rows.items()}
        self._finish_index(per_channel)

    def _scan_records(
        self,
        buf: memoryview,
        pos: int,
        end: int,
        chunk_no: int,
        rows: dict[int, list[tuple[int, int, int]]],
    ) -> None:
        while pos < end:
            if pos + 9 > end:
                raise EOFError(pos)
            op, length = REC.unpack_from(buf, pos)
            b0, b1 = pos + 9, pos + 9 + length
            if b1 > end:
                raise EOFError(pos)
            if op == OP_SCHEMA:
                s = parse_record(Schema, buf[b0:b1])
                self._schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = parse_record(Channel, buf[b0:b1])
                self._channels[c.id] = c
            elif op == OP_MESSAGE:
                cid, _, log_time, _ = MSG.unpack_from(buf, b0)
                if cid in self._channels:
                    rows.setdefault(cid, []).append((log_time, chunk_no, pos))
            pos = b1

    # -- fetching -----------------------------------------------------------
    def _pread(self, pos: int, n: int) -> bytes:
        """``n`` bytes at ``pos`` by a positioned read (no mapped pages stay resident)."""
        if self._fh is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        data = os.pread(self._fh.fileno(), n, pos)
        if len(data) < n:
            raise ValueError(f"file ends at {pos + len(data)}, record needs {pos + n}")
        return data

    def _chunk_data(self, chunk_no: int, end: int | None = None) -> bytearray | memoryview:
        """A chunk's records, decompressed at least up to byte ``end`` (all if ``None``)."""
        start, comp, clen, usize = self._chunks[chunk_no]
        mm = self._mm_()
        if comp == "":
            return memoryview(mm)[start : start + clen]
        inflater = self._cache.get(chunk_no)
        if inflater is None:
            inflater = Inflater(comp, start, clen, usize, self._pread)
            self._cache[chunk_no] = inflater
            while len(self._cache) > CHUNK_CACHE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(chunk_no)
        return inflater.upto(usize if end is None else end)

    def _read_message(self, cid: int, chunk_no: int, offset: int) -> RawMessage:
        try:
            return self._read_message_at(cid, chunk_no, offset)
        except (ValueError, struct.error) as err:
            raise LogReadError(
                f"{str(self.path)!r}: unreadable message in chunk {chunk_no}: {err}"
            ) from err

    def _read_message_at(self, cid: int, chunk_no: int, offset: int) -> RawMessage:
        """Read one message record: ``pread`` where it lies as-is in the file, else inflate."""
        if chunk_no < 0 or self._chunks[chunk_no][1] == "":
            pos = offset if chunk_no < 0 else self._chunks[chunk_no][0] + offset
            head = self._pread(pos, 31)
            op, length = REC.unpack_from(head, 0)
            if op != OP_MESSAGE or length < 22:
                raise ValueError(f"no message record at offset {offset}")
            _, _, log_time, publish_time = MSG.unpack_from(head, 9)
            data = self._pread(pos + 31, length - 22)
        else:
            buf = self._chunk_data(chunk_no, offset + 9)
            if len(buf) < offset + 9:
                raise ValueError(f"chunk ends before offset {offset}")
            (length,) = U64.unpack_from(buf, offset + 1)
            buf = self._chunk_data(chunk_no, offset + 9 + length)
            op, length = REC.unpack_from(buf, offset)
            if op != OP_MESSAGE or offset + 9 + length > len(buf):
                raise ValueError(f"no message record at offset {offset}")
            _, _, log_time, publish_time = MSG.unpack_from(buf, offset + 9)
            data = bytes(memoryview(buf)[offset + 31 : offset + 9 + length])
        ch = self._channels[cid]
        schema = self._schemas.get(ch.schema_id)
        return RawMessage(
            topic=ch.topic,
            msgtype=self._msgtype(ch),
            log_time_ns=int(log_time),
            publish_time_ns=int(publish_time),
            data=data,
            message_encoding=ch.message_encoding,
            schema_name=schema.name if schema else "",
            schema_encoding=schema.encoding if schema else "",
            schema_data=bytes(schema.data) if schema else b"",
        )

    def _msgtype(self, ch: Channel) -> str:
        schema = self._schemas.get(ch.schema_id)
        if schema is None or not schema.name:
            return ch.message_encoding or "unknown"
        return normalize_msgtype(schema.name) if schema.encoding.startswith("ros") else schema.name

    def _channel_ids(self, topic: str) -> list[int]:
        ids = [cid for cid, ch in self._channels.items() if ch.topic == topic]
        if not ids:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        return ids

    def _rows(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``(log_time, chunk, offset)`` of a topic in time order and their channel ids."""
        ids = self._channel_ids(topic)
        if len(ids) == 1:
            rows = self._index[ids[0]]
            return rows, np.full(len(rows), ids[0], dtype=np.int64)
        rows = np.concatenate([self._index[c] for c in ids])
        cids = np.concatenate([np.full(len(self._index[c]), c) for c in ids])
        order = np.argsort(rows[:, 0], kind="stable")
        return rows[order], cids[order]

    def message_times(self, topic: str) -> np.ndarray:
        """Log times (ns, int64) of a topic's messages in time order, from the index."""
        return self._rows(topic)[0][:, 0].copy()

    def fetch(self, topic: str, indices: Sequence[int]) -> Iterator[tuple[int, RawMessage]]:
        """Yield ``(i, message)`` for the given positions in ``message_times(topic)``."""
        rows, cids = self._rows(topic)
        for i in indices:
            _, chunk_no, offset = rows[i]
            yield int(i), self._read_message(int(cids[i]), int(chunk_no), int(offset))

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        """Undecoded messages of ``topics`` (all if ``None``) in ``[start_ns, end_ns]``, time order."""
        wanted = set(topics) if topics is not None else None
        blocks, cid_blocks = [], []
        for cid, ch in self._channels.items():
            if wanted is not None and ch.topic not in wanted:
                continue
            rows = self._index[cid]
            keep = np.ones(len(rows), dtype=bool)
            if start_ns is not None:
                keep &= rows[:, 0] >= start_ns
            if end_ns is not None:
                keep &= rows[:, 0] <= end_ns
            blocks.append(rows[keep])
            cid_blocks.append(np.full(int(keep.sum()), cid, dtype=np.int64))
        if not blocks:
            return
        rows = np.concatenate(blocks)
        cids = np.concatenate(cid_blocks)
        order = np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))
        for j in order:
            yield self._read_message(int(cids[j]), int(rows[j, 1]), int(rows[j, 2]))

    def decode(self, raw: RawMessage) -> Any:
        """Deserialise one payload with the decoder for its channel's encoding and schema."""
        cid = self._channel_for(raw)
        dec = self._decoders.get(cid)
        if dec is None:
            dec = self._decoder_for(self._channels[cid])
            self._decoders[cid] = dec
        try:
            return dec(raw.data)
        except Exception as err:  # decoders raise anything on bad bytes
            raise DecodeError(
                f"{str(self.path)!r}: cannot decode {raw.topic!r} message at {raw.log_time_ns}: {err}"
            ) from err

    def _channel_for(self, raw: RawMessage) -> int:
        for cid, ch in self._channels.items():
            if ch.topic == raw.topic and ch.message_encoding == raw.message_encoding:
                return cid
        raise DecodeError(f"{str(self.path)!r}: no channel for topic {raw.topic!r}")

    def _decoder_for(self, ch: Channel) -> Callable[[bytes], Any]:
        return decoder_for(self.path, ch, self._schemas.get(ch.schema_id))

    # -- info ---------------------------------------------------------------
    def _format(self) -> str:
        prof = self._profile
        if prof in ("ros1", "ros2"):
            return f"mcap-{prof}"
        encs = [ch.message_encoding for ch in self._channels.values()]
        for enc, name in (
            ("protobuf", "mcap-protobuf"),
            ("cdr", "mcap-ros2"),
            ("ros1", "mcap-ros1"),
        ):
            if enc in encs:
                return name
        return "mcap-json" if "json" in encs else "mcap"

    def _make_info(self) -> LogInfo:
        topics: dict[str, list[Any]] = {}
        for cid, ch in sorted(self._channels.items()):
            rows = self._index[cid]
            t = topics.setdefault(ch.topic, [self._msgtype(ch), 0, None, None, ch.message_encoding])
            t[1] += len(rows)
            if len(rows):
                lo, hi = int(rows[0, 0]), int(rows[-1, 0])
                t[2] = lo if t[2] is None else min(t[2], lo)
                t[3] = hi if t[3] is None else max(t[3], hi)
        infos = tuple(
            TopicInfo(name, v[0], v[1], v[2], v[3], topic_role(name, v[0]), v[4])
            for name, v in sorted(topics.items())
        )
        starts = [t.start_ns for t in infos if t.start_ns is not None]
        ends = [t.end_ns for t in infos if t.end_ns is not None]
        return LogInfo(
            path=str(self.path),
            format=self._format(),
            start_ns=min(starts) if starts else None,
            end_ns=max(ends) if ends else None,
            topics=infos,
            warnings=tuple(self._warnings),
        )


__all__ = ["McapLog"]
