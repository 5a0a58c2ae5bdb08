"""The message index of an MCAP file, built from its summary or by one scan.

Nothing read from the file is trusted: every length, count and offset is
checked against the bounds of the record, chunk or file it claims to lie in
before anything is sliced, allocated or read. A summary or index that fails
any check (whatever the exception) is dropped for the linear scan; the scan
skips a damaged chunk (counting it) and stops at the first record that runs
past the end of the file, keeping what it recovered. Times are ``uint64``.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from logscan.errors import LogReadError
from logscan.logs.mcap_records import (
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
    parse_record,
)

#: Chunk number of a message that lies outside any chunk.
NO_CHUNK = int(np.iinfo(np.uint64).max)
#: Chunk compressions the reader can inflate.
COMPRESSIONS = ("", "zstd", "lz4")
#: What parsing a damaged record can raise (mcap's EndOfFile is an McapError, not an EOFError).
PARSE_ERRORS: tuple[type[BaseException], ...] = (
    EOFError,
    McapError,
    struct.error,
    UnicodeDecodeError,
    ValueError,
    IndexError,
    KeyError,
    OverflowError,
    MemoryError,
)
#: Bounds on a chunk's claimed uncompressed size (an allocation is never larger).
MAX_CHUNK = 1 << 32
MAX_RATIO = 2000
_MSG_HEAD = 9 + MSG.size  # opcode + length + channel/sequence/log/publish time


class _IndexUnusable(Exception):
    """The summary/index cannot be trusted; fall back to a linear scan."""


class _DamagedChunk(Exception):
    """One chunk cannot be read; the scan skips it."""


#: What scanning one chunk can raise (a tuple constant: mypy types it, not a starred tuple in the except).
_CHUNK_ERRORS: tuple[type[BaseException], ...] = (_DamagedChunk, *PARSE_ERRORS)


def _rows_array(rows: list[tuple[int, int, int]]) -> np.ndarray:
    return np.array(rows, dtype=np.uint64).reshape(-1, 3)


#: What reading a schema record or inflating a chunk in the data section can raise.
_SCHEMA_SEARCH_ERRORS: tuple[type[BaseException], ...] = (*PARSE_ERRORS, _DamagedChunk)

#: Where a chunk's records lie: ``(records start, compression, records length, uncompressed size)``.
ChunkLayout = tuple[int, str, int, int]
#: All of a chunk's records (decompressed), given its number and layout.
ChunkData = Callable[[int, ChunkLayout], "bytes | memoryview"]


class McapIndex:
    """What one MCAP file holds and where: its profile, schemas, channels, chunks and messages.

    ``chunks`` are :data:`ChunkLayout` tuples; ``rows`` holds, per channel, the
    ``(log_time, chunk, offset)`` of each message as ``uint64`` rows sorted by time
    (:data:`NO_CHUNK` for a message outside any chunk). ``from_summary``: built from
    the summary and message indexes (False: by one linear scan). ``warnings``: what
    building it found (a fallback to the scan, a truncation, damaged chunks).
    Built by :meth:`read` from the mapped file; read-only afterwards.
    """

    def __init__(self, path: Path, mm: mmap.mmap, chunk_data: ChunkData) -> None:
        self.path = path
        self.size = len(mm)
        self.profile = ""
        self.from_summary = False
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunks: list[ChunkLayout] = []
        self.rows: dict[int, np.ndarray] = {}
        self.statistics: Statistics | None = None
        self.warnings: list[str] = []
        self._mm = mm
        self._chunk_data_of: ChunkData | None = chunk_data

    @classmethod
    def read(cls, path: Path, mm: mmap.mmap, chunk_data: ChunkData) -> McapIndex:
        """Read the header and index the messages of the mapped file ``mm``.

        ``chunk_data`` inflates a chunk (the reader's cache keeps what it inflates for
        the fetches that follow). Raises :class:`LogReadError` for a file that is no MCAP.
        """
        index = cls(path, mm, chunk_data)
        try:
            index.profile = index._read_header()
            index.from_summary = index._build_index()
        finally:
            index._chunk_data_of = None  # the reader's: no cycle between it and its index
        return index

    # -- asking it ------------------------------------------------------------
    def channel_ids(self, topic: str) -> list[int]:
        """The ids of the channels of ``topic`` (LogReadError when there is none)."""
        ids = [cid for cid, ch in self.channels.items() if ch.topic == topic]
        if not ids:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        return ids

    def topic_rows(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``(log_time, chunk, offset)`` of a topic in time order and their channel ids."""
        ids = self.channel_ids(topic)
        if len(ids) == 1:
            rows = self.rows[ids[0]]
            return rows, np.full(len(rows), ids[0], dtype=np.int64)
        rows = np.concatenate([self.rows[c] for c in ids])
        cids = np.concatenate([np.full(len(self.rows[c]), c) for c in ids])
        order = np.argsort(rows[:, 0], kind="stable")
        return rows[order], cids[order]

    # -- building it ----------------------------------------------------------
    def _chunk_data(self, chunk_no: int) -> bytes | memoryview:
        if self._chunk_data_of is None:
            raise LogReadError(f"{str(self.path)!r}: the index is built already")
        return self._chunk_data_of(chunk_no, self.chunks[chunk_no])

    def _record_at(self, pos: int, limit: int) -> tuple[int, int, int]:
        """Return ``(opcode, body_start, body_end)`` of the record at ``pos`` or raise EOFError."""
        if pos < 0 or pos + 9 > limit:
            raise EOFError(f"record at byte {pos} runs past byte {limit}")
        op, length = REC.unpack_from(self._mm, pos)
        end = pos + 9 + length
        if end > limit:
            raise EOFError(f"record at byte {pos} claims {length} bytes, past byte {limit}")
        return op, pos + 9, end

    def _read_header(self) -> str:
        try:
            op, b0, b1 = self._record_at(8, self.size)
        except EOFError:
            raise LogReadError(f"{str(self.path)!r}: truncated MCAP (no header record)") from None
        if op != OP_HEADER:
            raise LogReadError(f"{str(self.path)!r}: MCAP does not start with a header record")
        if b0 + 4 > b1:
            raise LogReadError(f"{str(self.path)!r}: MCAP header record too short")
        (n,) = struct.unpack_from("<I", self._mm, b0)
        return bytes(self._mm[b0 + 4 : min(b0 + 4 + n, b1)]).decode("utf-8", "replace")

    def _build_index(self) -> bool:
        """Index from the summary if it is sound, else by one scan; True for the summary."""
        try:
            self._index_from_summary()
            return True
        except _IndexUnusable as why:
            reason = str(why)
        except Exception as err:  # a damaged summary may fail in any way; the scan still reads it
            reason = f"unreadable index ({type(err).__name__}: {err})"
        self.chunks, self.channels, self.schemas = [], {}, {}
        self._linear_scan()
        if reason and not self.warnings:  # a truncation warning already says why
            self.warnings.append(f"{str(self.path)!r}: {reason}; read by linear scan")
        return False

    def _index_from_summary(self) -> None:
        mm = self._mm
        if self.size < 8 + FOOTER_LEN + 8 or mm[-8:] != MAGIC:
            raise _IndexUnusable("no footer (truncated or still being written)")
        fpos = self.size - 8 - FOOTER_LEN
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
                    self.schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = parse_record(Channel, mm[b0:b1])
                    self.channels[c.id] = c
                elif op == OP_CHUNK_INDEX:
                    chunk_indexes.append(parse_record(ChunkIndex, mm[b0:b1]))
                elif op == OP_STATISTICS:
                    self.statistics = parse_record(Statistics, mm[b0:b1])
                pos = b1
        except PARSE_ERRORS as err:
            raise _IndexUnusable(f"unreadable summary ({type(err).__name__})") from None
        if not chunk_indexes:
            raise _IndexUnusable("")  # unchunked file: messages are found by one scan
        per_channel: dict[int, list[np.ndarray]] = {}
        for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
            self._add_chunk_from_index(ci, per_channel)
        self._finish_index(per_channel)
        self._schemas_from_data(summary_start)

    def _schemas_from_data(self, data_end: int) -> None:
        """Read the schemas a summary names but does not hold from the data section.

        A writer may repeat channels in the summary but not schemas (the MCAP conformance
        suite's ``-rch`` files without ``-rsh``): without this, a channel's type read as its
        message encoding. Top-level records are walked by their lengths; a chunk is
        inflated only while a schema is still missing.
        """
        missing = {ch.schema_id for ch in self.channels.values() if ch.schema_id}
        missing -= set(self.schemas)
        if not missing:
            return
        starts = {layout[0]: k for k, layout in enumerate(self.chunks)}
        pos = 8
        while pos < data_end and missing:
            try:
                op, b0, b1 = self._record_at(pos, data_end)
            except EOFError:
                break
            try:
                if op == OP_SCHEMA:
                    self._keep_schema(parse_record(Schema, self._mm[b0:b1]), missing)
                elif op == OP_CHUNK:
                    chunk_no = starts.get(self._chunk_layout(b0, b1)[0])
                    if chunk_no is not None:
                        self._schemas_in(memoryview(self._chunk_data(chunk_no)), missing)
            except _SCHEMA_SEARCH_ERRORS:
                pass  # a damaged record hides its schemas; the channel keeps its encoding as type
            if op in (OP_DATA_END, OP_FOOTER):
                break
            pos = b1
        if missing:
            self.warnings.append(
                f"{str(self.path)!r}: schema id(s) {sorted(missing)} named by channels are in "
                "neither the summary nor the data section"
            )

    def _keep_schema(self, schema: Schema, missing: set[int]) -> None:
        if schema.id in missing:
            self.schemas[schema.id] = schema
            missing.discard(schema.id)

    def _schemas_in(self, buf: memoryview, missing: set[int]) -> None:
        pos, end = 0, len(buf)
        while pos + 9 <= end and missing:
            op, length = REC.unpack_from(buf, pos)
            b1 = pos + 9 + length
            if b1 > end:
                return
            if op == OP_SCHEMA:
                self._keep_schema(parse_record(Schema, buf[pos + 9 : b1]), missing)
            pos = b1

    def _chunk_layout(self, b0: int, b1: int) -> tuple[int, str, int, int]:
        """``(records start, compression, records length, uncompressed size)`` of a chunk body."""
        mm = self._mm
        if b0 + 32 > b1:
            raise _DamagedChunk("chunk record too short")
        (usize,) = U64.unpack_from(mm, b0 + 16)
        (clen,) = struct.unpack_from("<I", mm, b0 + 28)
        if b0 + 32 + clen + 8 > b1:
            raise _DamagedChunk(f"compression name of {clen} bytes overruns the chunk")
        comp = bytes(mm[b0 + 32 : b0 + 32 + clen]).decode("utf-8", "replace")
        rstart = b0 + 32 + clen + 8
        (rlen,) = U64.unpack_from(mm, rstart - 8)
        if rstart + rlen > b1:
            raise _DamagedChunk(f"records length {rlen} overruns the chunk")
        if comp not in COMPRESSIONS:
            raise _DamagedChunk(f"unsupported compression {comp!r}")
        if comp == "" and usize != rlen:
            raise _DamagedChunk(f"uncompressed chunk of {rlen} bytes claims {usize}")
        if usize > min(MAX_CHUNK, MAX_RATIO * rlen + (1 << 20)):
            raise _DamagedChunk(f"implausible uncompressed size {usize} for {rlen} bytes")
        return rstart, comp, rlen, usize

    def _add_chunk_from_index(
        self, ci: ChunkIndex, per_channel: dict[int, list[np.ndarray]]
    ) -> None:
        mm = self._mm
        if ci.chunk_start_offset + ci.chunk_length > self.size:
            raise _IndexUnusable(f"chunk at {ci.chunk_start_offset} outside the file")
        if not ci.message_index_offsets and ci.uncompressed_size > 0:
            raise _IndexUnusable("")  # valid but unindexed: scan quietly
        try:
            op, b0, b1 = self._record_at(ci.chunk_start_offset, self.size)
        except EOFError as err:
            raise _IndexUnusable(str(err)) from None
        if op != OP_CHUNK:
            raise _IndexUnusable(f"no chunk record at offset {ci.chunk_start_offset}")
        try:
            layout = self._chunk_layout(b0, b1)
        except _DamagedChunk as err:
            raise _IndexUnusable(f"chunk at {ci.chunk_start_offset}: {err}") from None
        usize = layout[3]
        chunk_no = len(self.chunks)
        self.chunks.append(layout)
        for cid, offset in ci.message_index_offsets.items():
            if cid not in self.channels:
                raise _IndexUnusable("")  # channels not repeated in the summary: scan quietly
            try:
                op, m0, m1 = self._record_at(offset, self.size)
            except EOFError as err:
                raise _IndexUnusable(str(err)) from None
            if op != OP_MESSAGE_INDEX or m0 + 6 > m1:
                raise _IndexUnusable(f"no message index at offset {offset}")
            (n,) = struct.unpack_from("<I", mm, m0 + 2)
            if n % 16 or m0 + 6 + n > m1:
                raise _IndexUnusable(f"message index at {offset} claims {n} bytes")
            entries = np.frombuffer(mm, dtype="<u8", count=n // 8, offset=m0 + 6).reshape(-1, 2)
            if entries.size and int(entries[:, 1].max()) + _MSG_HEAD > usize:
                raise _IndexUnusable(f"message index at {offset} points past its chunk")
            block = np.empty((len(entries), 3), dtype=np.uint64)
            block[:, 0] = entries[:, 0]
            block[:, 1] = chunk_no
            block[:, 2] = entries[:, 1]
            per_channel.setdefault(cid, []).append(block)

    def _finish_index(self, per_channel: dict[int, list[np.ndarray]]) -> None:
        """Sort each channel's ``(log_time, chunk, offset)`` rows by time, keeping file order on ties."""
        self.rows = {}
        for cid in self.channels:
            blocks = per_channel.get(cid)
            arr = np.concatenate(blocks) if blocks else np.empty((0, 3), dtype=np.uint64)
            order = np.lexsort((arr[:, 2], arr[:, 1], arr[:, 0]))
            self.rows[cid] = arr[order]

    def _linear_scan(self) -> None:
        """Walk every record once, noting where each message is; recover what is readable."""
        rows: dict[int, list[tuple[int, int, int]]] = {}
        bad_chunks: list[str] = []
        pos = 8
        stop: str | None = None
        while pos < self.size:
            try:
                op, b0, b1 = self._record_at(pos, self.size)
            except EOFError:
                stop = "truncated"
                break
            if op == OP_CHUNK:
                try:
                    self._scan_chunk(b0, b1, rows)
                except _CHUNK_ERRORS as err:
                    bad_chunks.append(f"byte {pos}: {err}")
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                try:
                    self._scan_records(memoryview(self._mm), pos, b1, NO_CHUNK, rows)
                except PARSE_ERRORS as err:
                    stop = f"corrupt ({type(err).__name__}: {err})"
                    break
            elif op in (OP_DATA_END, OP_FOOTER):
                break
            pos = b1
        count = sum(len(v) for v in rows.values())
        if stop is not None:
            self.warnings.append(
                f"{str(self.path)!r}: {stop} at byte {pos} of {self.size}; "
                f"recovered {count} messages"
            )
        if bad_chunks:
            self.warnings.append(
                f"{str(self.path)!r}: skipped {len(bad_chunks)} damaged chunk(s) "
                f"(first at {bad_chunks[0]})"
            )
        self._finish_index({cid: [_rows_array(r)] for cid, r in rows.items()})

    def _scan_chunk(self, b0: int, b1: int, rows: dict[int, list[tuple[int, int, int]]]) -> None:
        """Index one chunk's messages; nothing of a chunk that fails is kept."""
        layout = self._chunk_layout(b0, b1)
        chunk_no = len(self.chunks)
        self.chunks.append(layout)
        data = self._chunk_data(chunk_no)
        if len(data) != layout[3]:
            raise _DamagedChunk(f"inflates to {len(data)} bytes, not {layout[3]}")
        found: dict[int, list[tuple[int, int, int]]] = {}
        self._scan_records(memoryview(data), 0, len(data), chunk_no, found)
        for cid, r in found.items():
            rows.setdefault(cid, []).extend(r)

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
                raise EOFError(f"record header at {pos} past {end}")
            op, length = REC.unpack_from(buf, pos)
            b0, b1 = pos + 9, pos + 9 + length
            if b1 > end:
                raise EOFError(f"record at {pos} claims {length} bytes, past {end}")
            if op == OP_SCHEMA:
                s = parse_record(Schema, buf[b0:b1])
                self.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = parse_record(Channel, buf[b0:b1])
                self.channels[c.id] = c
            elif op == OP_MESSAGE:
                if length < MSG.size:
                    raise ValueError(f"message record at {pos} too short ({length} bytes)")
                cid, _, log_time, _ = MSG.unpack_from(buf, b0)
                if cid in self.channels:
                    rows.setdefault(cid, []).append((log_time, chunk_no, pos))
            pos = b1


__all__ = ["COMPRESSIONS", "NO_CHUNK", "PARSE_ERRORS", "ChunkData", "ChunkLayout", "McapIndex"]
