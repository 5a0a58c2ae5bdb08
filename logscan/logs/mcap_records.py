"""Low-level MCAP pieces for :mod:`logscan.logs.mcap_reader`: record layout, lazy
chunk decompression and the per-schema payload decoders (ROS 2 CDR with a ``ros2msg``
schema through rosbags' generated deserialisers, the upstream ``CompressedImage`` through
:mod:`logscan.logs.cdr_image`, the rest through mcap's decoder factories for ROS 2 CDR,
ROS 1 and protobuf; JSON into namespaces).
"""

from __future__ import annotations

import bisect
import contextlib
import functools
import importlib
import io
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Schema

from logscan.errors import DecodeError
from logscan.logs.base import decode_json, msg_sections

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 7, 8, 11, 15
FOOTER_LEN = 1 + 8 + 20
U64 = struct.Struct("<Q")
REC = struct.Struct("<BQ")
MSG = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
CHUNK_CACHE = 2
_FEED = 1 << 18  # compressed bytes handed to a decompressor at a time


#: Decoders by (encoding, schema): building one parses the schema, which costs more than
#: decoding a message, so they are shared by every log with the same schema in this process.
_DECODERS: dict[tuple[str, str, str, bytes], Callable[[bytes], Any]] = {}


@functools.cache
def _zstd() -> Any:
    """The zstd module: stdlib ``compression.zstd`` (3.14+) or its backport."""
    try:
        return importlib.import_module("compression.zstd")
    except ImportError:
        return importlib.import_module("backports.zstd")


class Inflater:
    """Decompresses one chunk lazily, only as far as the messages asked for so far.

    A sampled message sits on average half-way into its chunk, so stopping at
    its end saves about half of the decompression a whole-chunk read costs. The
    output is kept as the decompressor's pieces, never grown into one buffer: each
    fresh page of a growing buffer is a page fault, which costs more than decompressing
    into it, while pieces of one size reuse the memory the previous chunk's pieces were
    freed from.
    """

    def __init__(
        self,
        compression: str,
        start: int,
        length: int,
        size: int,
        read: Callable[[int, int], bytes],
    ) -> None:
        if compression == "zstd":
            self._dec: Any = _zstd().ZstdDecompressor()
        elif compression == "lz4":
            import lz4.frame

            self._dec = lz4.frame.LZ4FrameDecompressor()
        else:
            raise ValueError(f"unsupported chunk compression {compression!r}")
        self.compression = compression
        self._read = read
        self._pos, self._end = start, start + length
        self.size = size
        self._pieces: list[bytes] = []
        self._starts: list[int] = []  # offset of each piece in the decompressed chunk
        self.have = 0  # decompressed bytes so far

    def upto(self, end: int) -> int:
        """Decompress at least the first ``end`` bytes (or all there are); how many there are.

        Input is fed in small pieces so that only the compressed bytes needed are
        touched (the decompressors would otherwise copy the whole chunk in).
        """
        end = min(end, self.size)
        dec = self._dec
        while self.have < end and not getattr(dec, "eof", False):
            piece = b""
            if dec.needs_input:
                if self._pos >= self._end:
                    break
                piece = self._read(self._pos, min(_FEED, self._end - self._pos))
                self._pos += len(piece)
            try:
                out = dec.decompress(piece, max_length=end - self.have)
            except Exception as err:  # zstd/lz4 raise their own error types on bad data
                raise ValueError(f"corrupt {self.compression} chunk: {err}") from err
            if not out and not piece:
                break
            if out:
                self._pieces.append(out)
                self._starts.append(self.have)
                self.have += len(out)
        return self.have

    def bytes_at(self, start: int, stop: int) -> bytes:
        """Decompressed bytes ``[start, stop)`` (fewer where the chunk ends before ``stop``)."""
        stop = min(stop, self.upto(stop))
        if start >= stop:
            return b""
        k = bisect.bisect_right(self._starts, start) - 1
        parts = []
        while start < stop:
            piece, at = self._pieces[k], self._starts[k]
            parts.append(piece[start - at : stop - at])
            start = at + len(piece)
            k += 1
        return parts[0] if len(parts) == 1 else b"".join(parts)


def parse_record(cls: Any, body: bytes | memoryview) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def decoder_for(path: Path, ch: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
    """The (process-wide cached) payload decoder for a channel's encoding and schema."""
    enc = ch.message_encoding
    if enc == "json":
        return decode_json
    key = (enc, schema.name, schema.encoding, bytes(schema.data)) if schema else (enc, "", "", b"")
    cached = _DECODERS.get(key)
    if cached is None:
        cached = _DECODERS[key] = _make_decoder(path, ch, enc, schema)
    return cached


def typestore_decoder(msgtype: str) -> Callable[[bytes], Any] | None:
    """A CDR decoder from logscan's ROS 2 type store, for channels without a stored schema."""
    from logscan.logs.base import normalize_msgtype
    from logscan.logs.typestore import ros2_typestore

    store = ros2_typestore()
    name = normalize_msgtype(msgtype)
    if name not in store.types:
        return None

    def decode(data: bytes) -> Any:
        return store.deserialize_cdr(data, name)

    return decode


def ros2msg_decoder(schema: Schema) -> Callable[[bytes], Any] | None:
    """A CDR decoder built by rosbags from a ``ros2msg`` schema (its own definition, then
    ``MSG: pkg/Type`` sections), or None where rosbags cannot read the schema.

    rosbags generates a deserialiser per type, which decodes a detection array several
    times faster than ``mcap_ros2``'s interpreter. The messages carry the same fields and
    values; arrays of numbers come as numpy arrays (``tests/logs/test_mcap_reader.py``).
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    name = schema.name if "/msg/" in schema.name else schema.name.replace("/", "/msg/", 1)
    try:
        sections = msg_sections(schema.data.decode("utf-8"))
        if sections is None:
            return None
        types: dict[str, Any] = {}
        for typ, body in sections:
            types.update(get_types_from_msg(body, typ or name))
        store = get_typestore(Stores.EMPTY)
        store.register(types)
        store.get_msgdef(name)  # every nested type resolved now, not at the first message
    except Exception:  # rosbags raises its own errors, or anything, on a schema it cannot read
        return None

    def decode(data: bytes) -> Any:
        return store.deserialize_cdr(data, name)

    return decode


def _make_decoder(
    path: Path, ch: Channel, enc: str, schema: Schema | None
) -> Callable[[bytes], Any]:
    factory: Any = None
    if enc == "cdr" and schema is not None and schema.encoding == "ros2msg":
        from logscan.logs import cdr_image  # the camera message, without rosbags

        if cdr_image.is_standard(schema.name, bytes(schema.data)):
            return cdr_image.decode
        fast = ros2msg_decoder(schema)
        if fast is not None:
            return fast
    if enc == "cdr":
        from mcap_ros2.decoder import DecoderFactory as Ros2Factory

        factory = Ros2Factory()
    elif enc == "ros1":
        from mcap_ros1.decoder import DecoderFactory as Ros1Factory

        factory = Ros1Factory()
    elif enc == "protobuf":
        from mcap_protobuf.decoder import DecoderFactory as PbFactory

        factory = PbFactory()
    dec = None
    if factory is not None:
        try:
            # mcap_ros2 prints "Error with: ..." on a bad schema; the DecodeError says it
            with (
                contextlib.redirect_stdout(io.StringIO()),
                contextlib.redirect_stderr(io.StringIO()),
            ):
                dec = factory.decoder_for(enc, schema)
        except Exception as err:  # factories raise anything on bad schemas
            raise DecodeError(
                f"{str(path)!r}: unusable schema {schema.name if schema else None!r} "
                f"for topic {ch.topic!r}: {err}"
            ) from err
    if dec is None:
        raise DecodeError(
            f"{str(path)!r}: unknown message encoding {enc!r} "
            f"(schema {schema.encoding if schema else 'none'!r}) on topic {ch.topic!r}"
        )
    return dec


__all__ = [
    "CHUNK_CACHE",
    "FOOTER_LEN",
    "MAGIC",
    "MSG",
    "OP_CHANNEL",
    "OP_CHUNK",
    "OP_CHUNK_INDEX",
    "OP_DATA_END",
    "OP_FOOTER",
    "OP_HEADER",
    "OP_MESSAGE",
    "OP_MESSAGE_INDEX",
    "OP_SCHEMA",
    "OP_STATISTICS",
    "REC",
    "U64",
    "Inflater",
    "decoder_for",
    "parse_record",
    "typestore_decoder",
]
