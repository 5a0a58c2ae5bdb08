"""MCAP reader: the conformance idea (chunks, summary, index, padding) and bad input."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from logfiles import CAM, T0, TASK, jpeg, times_at, write_example_mcap, write_mcap_cdr
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

import logscan.logs.mcap_reader as mr
import logscan.logs.mcap_records as mrec
from logscan.errors import DecodeError, LogReadError
from logscan.logs import SampleStats, open_log, sample_frames, select_sample_indices
from logscan.logs.mcap_reader import McapLog

VARIANTS: dict[str, dict[str, Any]] = {
    "chunked-none": {},
    "chunked-zstd": {"compression": CompressionType.ZSTD},
    "chunked-lz4": {"compression": CompressionType.LZ4},
    "one-big-chunk": {"chunk_size": 1 << 30},
    "unchunked": {"use_chunking": False},
    "no-message-index": {"index_types": IndexType.CHUNK},
    "no-index": {"index_types": IndexType.NONE},
    "no-repeated-channels": {"repeat_channels": False, "repeat_schemas": False},
    "no-summary": {
        "index_types": IndexType.NONE,
        "repeat_channels": False,
        "repeat_schemas": False,
        "use_statistics": False,
        "use_summary_offsets": False,
    },
}
INDEXED = {"chunked-none", "chunked-zstd", "chunked-lz4", "one-big-chunk"}


def _reference(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message as mcap's own stream reader sees it, in log-time order."""
    channels: dict[int, str] = {}
    out = []
    for rec in StreamReader(str(path)).records:
        if type(rec).__name__ == "Channel":
            channels[rec.id] = rec.topic  # type: ignore[attr-defined]
        elif type(rec).__name__ == "Message":
            out.append((channels[rec.channel_id], rec.log_time, rec.data))  # type: ignore[attr-defined]
    return sorted(out, key=lambda m: m[1])


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_mcap_variants_read_every_message_like_mcap(variant: str, tmp_path: Path) -> None:
    path = write_mcap_cdr(tmp_path / f"{variant}.mcap", times_at(30, 2), **VARIANTS[variant])
    with McapLog(path) as log:
        got = [(r.topic, r.log_time_ns, r.data) for r in log.raw_messages()]
        assert log.indexed == (variant in INDEXED)
        assert log.info.warnings == ()
        frames = list(sample_frames(log, CAM))
    assert got == _reference(path)
    assert len(got) == 61
    assert [f.t_ns - T0 for f in frames] == [
        0,
        500_000_000,
        1_000_000_000,
        1_500_000_000,
        1_966_666_667,
    ]


def test_mcap_padded_records_are_skipped_by_length(tmp_path: Path) -> None:
    src = write_mcap_cdr(tmp_path / "plain.mcap", times_at(30, 1), **VARIANTS["no-summary"])
    blob = src.read_bytes()
    out, pos = bytearray(blob[:8]), 8
    while pos < len(blob) - 8:
        op, length = struct.unpack_from("<BQ", blob, pos)
        body = blob[pos + 9 : pos + 9 + length]
        pad = (
            b"\x00" * 7
            if op in (mrec.OP_HEADER, mrec.OP_SCHEMA, mrec.OP_CHANNEL, mrec.OP_CHUNK)
            else b""
        )
        out += struct.pack("<BQ", op, length + len(pad)) + body + pad
        pos += 9 + length
    out += blob[-8:]
    padded = tmp_path / "padded.mcap"
    padded.write_bytes(bytes(out))
    with McapLog(padded) as log:
        got = [(r.topic, r.log_time_ns, r.data) for r in log.raw_messages()]
    assert got == _reference(src) and len(got) == 31


def test_mcap_fetch_reads_uncompressed_messages_without_decompressing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_mcap_cdr(tmp_path / "a.mcap", times_at(30, 4))
    calls: list[str] = []
    real = mr.Inflater.__init__

    def counting(self: mr.Inflater, c: str, *args: Any) -> None:
        calls.append(c)
        real(self, c, *args)

    monkeypatch.setattr(mr.Inflater, "__init__", counting)
    with McapLog(path) as log:
        assert len(list(sample_frames(log, CAM))) == 9
    assert calls == []


def test_mcap_fetch_decompresses_each_needed_chunk_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_mcap_cdr(
        tmp_path / "z.mcap", times_at(30, 4), compression=CompressionType.ZSTD, chunk_size=3000
    )
    with McapLog(path) as log:
        index = log.index
        n_chunks = len(index.chunks)
        wanted = {
            int(index.rows[cid][i, 1])
            for cid, ch in index.channels.items()
            if ch.topic == CAM
            for i in [*range(0, 120, 15), 119]
        }
    calls: list[str] = []
    real = mr.Inflater.__init__

    def counting(self: mr.Inflater, c: str, *args: Any) -> None:
        calls.append(c)
        real(self, c, *args)

    monkeypatch.setattr(mr.Inflater, "__init__", counting)
    with McapLog(path) as log:
        frames = list(sample_frames(log, CAM))
    assert len(frames) == 9
    assert len(calls) == len(wanted) < n_chunks
    assert set(calls) == {"zstd"}


def test_mcap_truncated_file_recovers_readable_messages_with_warning(tmp_path: Path) -> None:
    path = write_mcap_cdr(tmp_path / "t.mcap", times_at(30, 4), compression=CompressionType.ZSTD)
    whole = len(_reference(path))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    with open_log(cut) as log:
        assert not log.indexed
        (warning,) = log.info.warnings
        got = list(log.raw_messages())
        frames = list(sample_frames(log, CAM))
    assert (
        "cut.mcap" in warning
        and "truncated" in warning
        and f"recovered {len(got)} messages" in warning
    )
    assert 0 < len(got) < whole
    assert len(frames) >= 2


def test_mcap_empty_and_non_mcap_files_fail_with_one_line(tmp_path: Path) -> None:
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("hello, not a log\n")
    with pytest.raises(LogReadError, match=r"empty\.mcap.*empty file"):
        open_log(tmp_path / "empty.mcap").open()
    with pytest.raises(LogReadError, match=r"text\.mcap.*not an MCAP file"):
        open_log(tmp_path / "text.mcap").open()


def test_mcap_unknown_encoding_raises_decode_error_and_counts_frames(tmp_path: Path) -> None:
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        sid = w.register_schema("sensor_msgs/msg/CompressedImage", "weird", b"?")
        cid = w.register_channel(CAM, "flatbuffer", sid)
        for t in times_at(10, 1):
            w.add_message(cid, t, b"\x00\x01", t)
        w.finish()
    stats = SampleStats()
    with open_log(path) as log:
        with pytest.raises(DecodeError, match=r"odd\.mcap.*unknown message encoding 'flatbuffer'"):
            next(log.messages())
        assert list(sample_frames(log, CAM, stats=stats)) == []
    assert stats.skipped == 3 and "flatbuffer" in stats.corrupt[0][1]


def test_mcap_corrupt_image_message_is_skipped_and_counted(tmp_path: Path) -> None:
    from logscan.logs.typestore import ros2_typestore

    ts = ros2_typestore()
    typ = "sensor_msgs/msg/CompressedImage"
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(typ, "ros2msg", ts.generate_msgdef(typ, ros_version=2)[0].encode())
        cid = w.register_channel(CAM, "cdr", sid)
        Img, Hdr, Time = (
            ts.types[n] for n in (typ, "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
        )
        for i, t in enumerate(times_at(2, 3)):
            data = b"\xff\xd8garbage" if i == 2 else jpeg(i)
            import numpy as np

            msg = Img(
                header=Hdr(stamp=Time(sec=0, nanosec=0), frame_id=""),
                format="jpeg",
                data=np.frombuffer(data, np.uint8),
            )
            w.add_message(cid, t, bytes(ts.serialize_cdr(msg, typ)), t)
        w.add_message(cid, T0 + 3_000_000_000, b"\x00\x01\x00", T0 + 3_000_000_000)  # broken CDR
        w.finish()
    stats = SampleStats()
    with open_log(path) as log:
        frames = list(sample_frames(log, CAM, 2.0, stats=stats))
    assert [f.t_ns - T0 for f in frames] == [
        0,
        500_000_000,
        1_500_000_000,
        2_000_000_000,
        2_500_000_000,
    ]
    assert stats.sampled == 5 and stats.skipped == 2
    assert all("bad.mcap" in reason for _, reason in stats.corrupt)
    assert "corrupt jpeg" in stats.corrupt[0][1]


def test_mcap_reader_matches_make_reader_on_topic_filter(tmp_path: Path) -> None:
    path = write_mcap_cdr(tmp_path / "f.mcap", times_at(30, 1), compression=CompressionType.LZ4)
    with open(path, "rb") as fh:
        ref = [(c.topic, m.log_time) for _, c, m in make_reader(fh).iter_messages(topics=[TASK])]
    with McapLog(path) as log:
        assert [(r.topic, r.log_time_ns) for r in log.raw_messages([TASK])] == ref


def _records(blob: bytes, start: int = 8) -> list[tuple[int, int, int]]:
    out, pos = [], start
    while pos + 9 <= len(blob):
        op, n = struct.unpack_from("<BQ", blob, pos)
        if pos + 9 + n > len(blob):
            break
        out.append((op, pos, n))
        pos += 9 + n
    return out


def _summary_records(blob: bytes) -> list[tuple[int, int, int]]:
    (start,) = struct.unpack_from("<Q", blob, len(blob) - 8 - 29 + 9)
    return _records(blob, start)


def _patched(tmp_path: Path, name: str, blob: bytearray) -> Path:
    out = tmp_path / name
    out.write_bytes(bytes(blob))
    return out


@pytest.mark.parametrize(
    "damage",
    ["schema-end-of-file", "message-index-offset-past-eof", "message-index-length", "chunk-length"],
)
def test_mcap_damaged_index_falls_back_to_the_scan_with_a_warning(
    damage: str, tmp_path: Path
) -> None:
    src = write_mcap_cdr(tmp_path / "src.mcap", times_at(30, 1), compression=CompressionType.LZ4)
    blob = bytearray(src.read_bytes())
    summary = _summary_records(blob)
    if damage == "schema-end-of-file":  # mcap's EndOfFile (an McapError, not an EOFError)
        _, pos, _ = next(r for r in summary if r[0] == 3)
        struct.pack_into("<I", blob, pos + 9 + 2, 0x7FFFFFFF)
    elif damage == "message-index-offset-past-eof":
        _, pos, _ = next(r for r in summary if r[0] == 8)
        struct.pack_into("<Q", blob, pos + 9 + 32 + 4 + 2, 1 << 40)
    elif damage == "message-index-length":
        _, pos, _ = next(r for r in _records(blob) if r[0] == 7)
        struct.pack_into("<I", blob, pos + 9 + 2, 17)
    else:
        _, pos, _ = next(r for r in summary if r[0] == 8)
        struct.pack_into("<Q", blob, pos + 9 + 24, 1 << 62)
    bad = _patched(tmp_path, "bad.mcap", blob)
    with McapLog(bad) as log:
        (warning,) = log.info.warnings
        got = [(r.topic, r.log_time_ns, r.data) for r in log.raw_messages()]
        assert not log.indexed
    assert "bad.mcap" in warning and "linear scan" in warning and "\n" not in warning
    assert got == _reference(src)


def test_mcap_scan_skips_a_damaged_chunk_with_a_count(tmp_path: Path) -> None:
    src = write_mcap_cdr(
        tmp_path / "src.mcap",
        times_at(30, 2),
        compression=CompressionType.ZSTD,
        **VARIANTS["no-summary"],
    )
    blob = bytearray(src.read_bytes())
    chunks = [r for r in _records(blob) if r[0] == 6]
    _, pos, n = chunks[1]
    blob[pos + 9 + 60 : pos + 9 + n] = b"\xee" * (n - 60)
    bad = _patched(tmp_path, "bad.mcap", blob)
    with McapLog(bad) as log:
        (warning,) = log.info.warnings
        got = list(log.raw_messages())
        frames = list(sample_frames(log, CAM))
    assert "skipped 1 damaged chunk(s)" in warning and f"byte {pos}" in warning
    assert 0 < len(got) < len(_reference(src)) and len(frames) >= 2


def test_mcap_message_length_past_its_chunk_is_a_counted_unreadable_frame(tmp_path: Path) -> None:
    src = write_mcap_cdr(tmp_path / "src.mcap", times_at(10, 1))
    blob = bytearray(src.read_bytes())
    _, cpos, _ = next(r for r in _records(blob) if r[0] == 6)
    (clen,) = struct.unpack_from("<I", blob, cpos + 9 + 28)
    inner = _records(blob, cpos + 9 + 32 + clen + 8)
    _, mpos, _ = next(r for r in inner if r[0] == 5)
    struct.pack_into("<Q", blob, mpos + 1, (1 << 63) + 5)  # would be an 8 EiB pread
    bad = _patched(tmp_path, "bad.mcap", blob)
    stats = SampleStats()
    with McapLog(bad) as log:
        assert log.indexed
        frames = list(sample_frames(log, CAM, stats=stats))
    assert len(frames) == 2 and stats.skipped == 1
    assert "bad.mcap" in stats.corrupt[0][1] and "length" in stats.corrupt[0][1]


@pytest.mark.parametrize("chunked", [True, False])
def test_mcap_log_times_beyond_int64_are_read_and_sampled(chunked: bool, tmp_path: Path) -> None:
    base = (1 << 64) - 10_000_000_000  # 10 s before the end of the uint64 range
    times = [base + k * 100_000_000 for k in range(100)]  # 10 Hz up to 2**64 - 1 s
    path = tmp_path / "late.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE, use_chunking=chunked)
        w.start(profile="", library="test")
        cid = w.register_channel("/x", "json", 0)
        for t in times:
            w.add_message(cid, t, b"{}", t)
        w.finish()
    with McapLog(path) as log:
        got = log.message_times("/x")
        topic = log.info.topics[0]
        assert got.dtype == np.uint64 and got.tolist() == times
        assert topic.start_ns == times[0] and topic.end_ns == times[-1]
        assert [r.log_time_ns for r in log.raw_messages(["/x"], times[-2], None)] == times[-2:]
    chosen = select_sample_indices(got, 2.0)
    assert chosen.tolist() == [*range(0, 100, 5), 99]


def _plain(v: Any) -> Any:
    """A decoded message as builtins: fields by name, byte arrays as bytes, other arrays as lists."""
    if isinstance(v, np.ndarray):
        return v.tobytes() if v.dtype == np.uint8 else [_plain(x) for x in v.tolist()]
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if v is None or isinstance(v, (int, float, str, bool)):
        return v
    names = getattr(v, "__dataclass_fields__", None) or getattr(v, "__slots__", None) or vars(v)
    return {n: _plain(getattr(v, n)) for n in names if not n.startswith("__")}


@pytest.mark.parametrize(
    "log", ["drive/strange_object_01.mcap", "drive/anomalous_stop_sign_02.mcap"]
)
def test_ros2msg_decoder_gives_what_mcap_ros2_gives(log: str) -> None:
    """rosbags' generated deserialisers against mcap_ros2's, message for message (detections
    with nested hypotheses and poses, compressed and raw images, strings, floats)."""
    from mcap_ros2.decoder import DecoderFactory

    path = Path(__file__).resolve().parents[2] / "sample_logs" / log
    pairs: dict[int, tuple[Any, Any]] = {}
    seen: dict[str, int] = {}
    with open(path, "rb") as fh:
        for schema, _ch, msg in make_reader(fh).iter_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            if schema.id not in pairs:
                fast = mrec.ros2msg_decoder(schema)
                assert fast is not None, schema.name
                pairs[schema.id] = (DecoderFactory().decoder_for("cdr", schema), fast)
            if seen.get(schema.name, 0) >= 60:  # enough of each type (a raw image is 0.9 MB)
                continue
            reference, fast = pairs[schema.id]
            assert _plain(fast(msg.data)) == _plain(reference(msg.data)), schema.name
            seen[schema.name] = seen.get(schema.name, 0) + 1
    assert len(seen) >= 3 and sum(seen.values()) >= 150, seen
    with open_log(path) as lg:  # and the reader uses it
        cam = lg.info.topics_with_role("camera")[0].name
        assert len(list(sample_frames(lg, cam, 2.0))) > 10


def test_ros2msg_decoder_refuses_a_schema_it_cannot_resolve_and_mcap_ros2_is_used() -> None:
    from mcap.records import Schema

    partial = Schema(id=1, name="my_msgs/msg/Thing", encoding="ros2msg", data=b"Nested n\nint32 k")
    assert mrec.ros2msg_decoder(partial) is None  # Nested is not defined in the schema
    bad = Schema(id=2, name="my_msgs/msg/Bad", encoding="ros2msg", data=b"this is not a definition")
    assert mrec.ros2msg_decoder(bad) is None
    whole = Schema(
        id=3,
        name="my_msgs/msg/Thing",
        encoding="ros2msg",
        data=b"Nested n\nint32 k\n" + b"=" * 80 + b"\nMSG: my_msgs/Nested\nfloat64 x\nstring s",
    )
    decode = mrec.ros2msg_decoder(whole)
    assert decode is not None
    payload = b"\x00\x01\x00\x00" + struct.pack("<d", 1.5) + struct.pack("<I", 3) + b"ab\x00"
    payload += b"\x00" * (-len(payload) % 4) + struct.pack("<i", 7)
    got = decode(payload)
    assert (got.n.x, got.n.s, got.k) == (1.5, "ab", 7)


# -- summaries that repeat channels but not schemas (the conformance suite's `-rch` files) ------
SUMMARY_VARIANTS: dict[str, dict[str, Any]] = {
    "chunked-chunk-indexed": {"index_types": IndexType.ALL},
    "chunked-zstd": {"compression": CompressionType.ZSTD},
    "chunked-no-message-index": {"index_types": IndexType.CHUNK},
    "unchunked": {"use_chunking": False},
}


@pytest.mark.parametrize("variant", sorted(SUMMARY_VARIANTS))
def test_schema_names_come_from_the_data_section_when_the_summary_lacks_them(
    tmp_path: Path, variant: str
) -> None:
    path = write_example_mcap(tmp_path / "x.mcap", **SUMMARY_VARIANTS[variant])
    with McapLog(path) as lg:
        info = lg.info
        types = {t.name: (t.msgtype, t.count) for t in info.topics}
        assert types == {"/a": ("Example", 10), "/b": ("Example", 10), "/c": ("Other", 5)}
        assert not info.errors and not [w for w in info.warnings if "schema" in w]
        assert lg.decode(next(lg.raw_messages(["/c"]))).x == 1


def test_an_unknown_message_encoding_is_an_error_naming_it_and_the_topics_stay_listed(
    tmp_path: Path,
) -> None:
    path = write_example_mcap(tmp_path / "x.mcap", encoding="wrong_format")
    with McapLog(path) as lg:
        assert [t.msgtype for t in lg.info.topics] == ["Example", "Example", "Other"]
        assert len(lg.info.errors) == 1
        assert "unsupported message encoding 'wrong_format'" in lg.info.errors[0]


def test_one_unknown_encoding_beside_readable_channels_is_a_warning_per_channel(
    tmp_path: Path,
) -> None:
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="", library="test")
        s = w.register_schema("Example", "jsonschema", b"{}")
        good = w.register_channel("/good", "json", s)
        bad = w.register_channel("/bad", "cbor2", s)
        for i in range(3):
            w.add_message(good, log_time=T0 + i, data=b"{}", publish_time=T0 + i)
            w.add_message(bad, log_time=T0 + i, data=b"\xa0", publish_time=T0 + i)
        w.finish()
    with McapLog(path) as lg:
        assert lg.info.errors == ()
        bad_lines = [w for w in lg.info.warnings if "'/bad'" in w]
        assert len(bad_lines) == 1 and "'cbor2'" in bad_lines[0]


def test_no_rate_for_a_span_too_short_to_measure(tmp_path: Path) -> None:
    path = write_example_mcap(tmp_path / "x.mcap", n=800, span_ns=2_000)  # 800 messages in 2 us
    with McapLog(path) as lg:
        assert all(t.rate_hz is None for t in lg.info.topics)
    path = write_example_mcap(tmp_path / "y.mcap", n=10, span_ns=90_000_000)
    with McapLog(path) as lg:
        assert lg.info.topics[0].rate_hz == pytest.approx(100.0)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_mcap_log_holds_its_index_and_asks_it(variant: str, tmp_path: Path) -> None:
    import mmap

    from logscan.logs.mcap_index import McapIndex

    path = write_mcap_cdr(tmp_path / f"{variant}.mcap", times_at(30, 2), **VARIANTS[variant])
    with McapLog(path) as log:
        index = log.index
        assert index.from_summary == log.indexed and index.size == path.stat().st_size
        assert index._chunk_data_of is None  # built: no reference back to the reader
        rows, cids = index.topic_rows(CAM)
        cam_ids = {c for c, ch in index.channels.items() if ch.topic == CAM}
        assert list(log.message_times(CAM)) == list(rows[:, 0]) and set(cids) == cam_ids
        with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            again = McapIndex.read(path, mm, log._chunk_data)  # a value: built again, equal
            assert (again.from_summary, again.profile) == (index.from_summary, index.profile)
            assert again.chunks == index.chunks and again.warnings == index.warnings
            assert {c: r.tolist() for c, r in again.rows.items()} == {
                c: r.tolist() for c, r in index.rows.items()
            }
            del again
        with pytest.raises(LogReadError, match="no topic '/nope'"):
            index.topic_rows("/nope")
