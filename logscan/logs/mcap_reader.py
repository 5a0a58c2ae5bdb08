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
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from mcap.records import Channel

from logscan.errors import DecodeError, LogReadError
from logscan.logs.base import RawMessage, ReaderBase, clamp_u64, normalize_msgtype, topic_role
from logscan.logs.mcap_index import NO_CHUNK, PARSE_ERRORS, ChunkLayout, McapIndex
from logscan.logs.mcap_records import (
    CHUNK_CACHE,
    MAGIC,
    MSG,
    OP_MESSAGE,
    REC,
    Inflater,
    decoder_for,
    typestore_decoder,
)
from logscan.records import LogInfo, TopicInfo

#: What reading one message can raise (a tuple constant: mypy types it, not a starred tuple in the except).
_READ_ERRORS: tuple[type[BaseException], ...] = (*PARSE_ERRORS, OSError)

T = TypeVar("T")

_HEAD = 9 + MSG.size  # opcode, length, channel id, sequence, log and publish time

#: The message encodings logscan decodes (MCAP's well-known ``flatbuffer``, ``cbor`` and
#: ``msgpack`` are not among them).
MESSAGE_ENCODINGS = ("cdr", "ros1", "protobuf", "json")


class McapLog(ReaderBase):
    """A lazy, indexed reader of one ``.mcap`` file (any profile).

    ``open`` maps the file and builds its :class:`~logscan.logs.mcap_index.McapIndex`,
    which the reader asks where each message is. ``type_hints`` (topic -> ROS type, e.g. from a bag's ``metadata.yaml``) name
    the type of channels whose schema is missing or empty; such ``cdr`` channels
    are decoded with logscan's ROS 2 type store.
    """

    indexed: bool

    def __init__(self, path: Path | str, type_hints: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise LogReadError(f"{str(self.path)!r}: not a file")
        self._mm: mmap.mmap | None = None
        self._fh: io.BufferedReader | None = None
        self._info: LogInfo | None = None
        self._hints = dict(type_hints or {})
        self._index: McapIndex | None = None
        self.indexed = False

    # -- lifecycle ----------------------------------------------------------
    def open(self) -> None:
        """Map the file, read the header and build the per-channel message index."""
        if self._mm is not None:
            return
        size = self.path.stat().st_size
        if size == 0:
            raise LogReadError(f"{str(self.path)!r}: empty file (0 bytes)")
        try:
            self._fh = open(self.path, "rb")  # noqa: SIM115 - closed in close()
            self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as err:
            self.close()
            raise LogReadError(f"{str(self.path)!r}: cannot open: {err}") from err
        self._size = size
        if self._mm[:8] != MAGIC:
            self.close()
            raise LogReadError(f"{str(self.path)!r}: not an MCAP file (bad magic bytes)")
        self._cache: OrderedDict[int, Inflater] = OrderedDict()
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        try:
            self._index = McapIndex.read(self.path, self._mm, self._chunk_data)
            self.indexed = self._index.from_summary
            self._info = self._make_info()
        except BaseException:
            self.close()
            raise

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
        return self._opened(self._info)

    @property
    def index(self) -> McapIndex:
        """The file's message index (what is where), built by :meth:`open`."""
        return self._opened(self._index)

    def _opened(self, built: T | None) -> T:
        if built is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        return built

    # -- fetching -----------------------------------------------------------
    def _pread(self, pos: int, n: int) -> bytes:
        """``n`` bytes at ``pos`` by a positioned read (no mapped pages stay resident)."""
        if self._fh is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        if pos < 0 or n < 0 or pos + n > self._size:
            raise ValueError(f"read of {n} bytes at {pos} runs past the end of the file")
        data = os.pread(self._fh.fileno(), n, pos)
        if len(data) < n:
            raise ValueError(f"file ends at {pos + len(data)}, record needs {pos + n}")
        return data

    def _inflater(self, chunk_no: int, layout: ChunkLayout) -> Inflater:
        """The (cached) lazy decompressor of a compressed chunk."""
        inflater = self._cache.get(chunk_no)
        if inflater is None:
            start, comp, clen, usize = layout
            inflater = Inflater(comp, start, clen, usize, self._pread)
            self._cache[chunk_no] = inflater
            while len(self._cache) > CHUNK_CACHE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(chunk_no)
        return inflater

    def _chunk_data(self, chunk_no: int, layout: ChunkLayout) -> bytes | memoryview:
        """All of a chunk's records (decompressed); what is inflated stays in the cache."""
        start, comp, clen, usize = layout
        if comp == "":
            if self._mm is None:
                raise LogReadError(f"{str(self.path)!r}: reader is not open")
            return memoryview(self._mm)[start : start + clen]
        return self._inflater(chunk_no, layout).bytes_at(0, usize)

    def _read_message(self, cid: int, chunk_no: int, offset: int) -> RawMessage:
        try:
            return self._read_message_at(cid, chunk_no, offset)
        except _READ_ERRORS as err:
            where = f"at byte {offset}" if chunk_no == NO_CHUNK else f"in chunk {chunk_no}"
            raise LogReadError(f"{str(self.path)!r}: unreadable message {where}: {err}") from err

    def _read_message_at(self, cid: int, chunk_no: int, offset: int) -> RawMessage:
        """Read one message record: ``pread`` where it lies as-is in the file, else inflate
        its chunk as far as the record's end.

        The record's length is checked against its chunk (or the file) before the read.
        """
        index = self.index
        get: Callable[[int, int], bytes]
        layout = None if chunk_no == NO_CHUNK else index.chunks[chunk_no]
        if layout is None or layout[1] == "":
            base, limit = (0, self._size) if layout is None else (layout[0], layout[2])

            def get(a: int, b: int) -> bytes:
                return self._pread(base + a, b - a)
        else:
            limit, get = layout[3], self._inflater(chunk_no, layout).bytes_at
        if offset + _HEAD > limit:
            raise ValueError(f"no message record at offset {offset}")
        head = get(offset, offset + _HEAD)
        if len(head) < _HEAD:
            raise ValueError(f"chunk ends before the message record at offset {offset}")
        op, length = REC.unpack_from(head, 0)
        if op != OP_MESSAGE or length < MSG.size or offset + 9 + length > limit:
            raise ValueError(f"no message record at offset {offset} (length {length})")
        _, _, log_time, publish_time = MSG.unpack_from(head, 9)
        data = get(offset + _HEAD, offset + 9 + length)
        if len(data) < length - MSG.size:
            raise ValueError(f"chunk ends inside the message record at offset {offset}")
        ch = index.channels[cid]
        schema = index.schemas.get(ch.schema_id)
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
        schema = self.index.schemas.get(ch.schema_id)
        if schema is None or not schema.name:
            hint = self._hints.get(ch.topic)
            return normalize_msgtype(hint) if hint else ch.message_encoding or "unknown"
        return normalize_msgtype(schema.name) if schema.encoding.startswith("ros") else schema.name

    def message_times(self, topic: str) -> np.ndarray:
        """Log times (ns, ``uint64``) of a topic's messages in time order, from the index."""
        return self.index.topic_rows(topic)[0][:, 0].copy()

    def fetch(
        self, topic: str, indices: Sequence[int]
    ) -> Iterator[tuple[int, RawMessage | LogReadError]]:
        """Yield ``(i, message)`` for the given positions in ``message_times(topic)``.

        A message that cannot be read (damaged chunk or record) is yielded as its
        :class:`LogReadError` so that the caller counts it and goes on.
        """
        rows, cids = self.index.topic_rows(topic)
        for i in indices:
            _, chunk_no, offset = rows[i]
            try:
                yield int(i), self._read_message(int(cids[i]), int(chunk_no), int(offset))
            except LogReadError as err:
                yield int(i), err

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        """Undecoded messages of ``topics`` (all if ``None``) in ``[start_ns, end_ns]``, time order."""
        wanted = set(topics) if topics is not None else None
        index = self.index
        blocks, cid_blocks = [], []
        for cid, ch in index.channels.items():
            if wanted is not None and ch.topic not in wanted:
                continue
            rows = index.rows[cid]
            keep = np.ones(len(rows), dtype=bool)
            if start_ns is not None:
                keep &= rows[:, 0] >= clamp_u64(start_ns)
            if end_ns is not None:
                keep &= rows[:, 0] <= clamp_u64(end_ns)
                if end_ns < 0:
                    keep[:] = False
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
            dec = self._decoder_for(self.index.channels[cid])
            self._decoders[cid] = dec
        try:
            return dec(raw.data)
        except Exception as err:  # decoders raise anything on bad bytes
            raise DecodeError(
                f"{str(self.path)!r}: cannot decode {raw.topic!r} message at {raw.log_time_ns}: {err}"
            ) from err

    def _channel_for(self, raw: RawMessage) -> int:
        for cid, ch in self.index.channels.items():
            if ch.topic == raw.topic and ch.message_encoding == raw.message_encoding:
                return cid
        raise DecodeError(f"{str(self.path)!r}: no channel for topic {raw.topic!r}")

    def _decoder_for(self, ch: Channel) -> Callable[[bytes], Any]:
        schema = self.index.schemas.get(ch.schema_id)
        if ch.message_encoding == "cdr" and (schema is None or not schema.data):
            name = schema.name if schema is not None and schema.name else self._hints.get(ch.topic)
            dec = typestore_decoder(name) if name else None
            if dec is not None:
                return dec
        return decoder_for(self.path, ch, schema)

    # -- info ---------------------------------------------------------------
    def _format(self) -> str:
        prof = self.index.profile
        if prof in ("ros1", "ros2"):
            return f"mcap-{prof}"
        encs = [ch.message_encoding for ch in self.index.channels.values()]
        for enc, name in (
            ("protobuf", "mcap-protobuf"),
            ("cdr", "mcap-ros2"),
            ("ros1", "mcap-ros1"),
        ):
            if enc in encs:
                return name
        return "mcap-json" if "json" in encs else "mcap"

    def _check_encodings(self) -> None:
        """One warning per channel whose message encoding logscan cannot decode; an error of the
        log (``LogInfo.errors``) when no channel with messages has one it can (rosbag2's
        ``wrong_rmw_test`` declares ``wrong_format``). The topics are still listed."""
        index = self.index
        unknown: dict[str, list[str]] = {}
        readable = 0
        for cid, ch in sorted(index.channels.items()):
            if ch.message_encoding in MESSAGE_ENCODINGS:
                readable += len(index.rows[cid]) > 0
            else:
                unknown.setdefault(ch.message_encoding, []).append(ch.topic)
        if not unknown:
            return
        known = ", ".join(MESSAGE_ENCODINGS)
        if not readable:
            encs = ", ".join(repr(e) for e in unknown)
            self._errors.append(
                f"{str(self.path)!r}: unsupported message encoding {encs} on every channel "
                f"(logscan decodes {known}): no message can be read"
            )
            return
        for enc, topics in unknown.items():
            for topic in topics:
                self._warnings.append(
                    f"{str(self.path)!r}: topic {topic!r} has message encoding {enc!r}, which "
                    f"logscan cannot decode (it reads {known}): its messages are unread"
                )

    def _make_info(self) -> LogInfo:
        index = self.index
        self._warnings: list[str] = list(index.warnings)
        self._errors: list[str] = []
        self._check_encodings()
        topics: dict[str, list[Any]] = {}
        for cid, ch in sorted(index.channels.items()):
            rows = index.rows[cid]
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
            errors=tuple(self._errors),
        )


__all__ = ["MESSAGE_ENCODINGS", "McapLog"]
