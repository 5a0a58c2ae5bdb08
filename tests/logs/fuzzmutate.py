"""Seeds and mutations for the fuzzer (see fuzzlib.py, which runs them).

Seeds are small real logs of every format; a mutant is a seed with one damage
applied the way files get damaged: truncation, bit flips, zeroed and 0xFF
ranges, corrupted record length fields, duplicated and dropped chunks, extreme
timestamps, corrupted sqlite pages and message BLOBs, edited ``metadata.yaml``.
"""

from __future__ import annotations

import random
import shutil
import sqlite3
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

# -- seeds -------------------------------------------------------------------


def make_seeds(root: Path) -> dict[str, Path]:
    """One small log per format under ``root``; returns kind -> path."""
    from logfiles import times_at, write_db3, write_mcap_cdr, write_ros1_bag, write_ros2_bag
    from mcap.writer import CompressionType

    root.mkdir(parents=True, exist_ok=True)
    t = times_at(6, 1.5)  # 9 frames plus a task message
    seeds = {
        "mcap-chunked": write_mcap_cdr(root / "chunked.mcap", t, chunk_size=2048),
        "mcap-unchunked": write_mcap_cdr(root / "unchunked.mcap", t, use_chunking=False),
        "mcap-zstd": write_mcap_cdr(
            root / "zstd.mcap", t, chunk_size=2048, compression=CompressionType.ZSTD
        ),
        "mcap-lz4": write_mcap_cdr(
            root / "lz4.mcap", t, chunk_size=2048, compression=CompressionType.LZ4
        ),
        "ros1-bag": write_ros1_bag(root / "plain.bag", t),
        "ros1-bag-bz2": write_ros1_bag(root / "bz2.bag", t, False, "bz2", 2048),
        "ros1-bag-lz4": write_ros1_bag(root / "lz4.bag", t, False, "lz4", 2048),
        "ros2-db3": write_db3(root / "bare.db3", t),
        "ros2-bag-sqlite": write_ros2_bag(root / "sqlitebag", t),
        "ros2-bag-mcap": write_ros2_bag(root / "mcapbag", t, storage="mcap"),
    }
    return seeds


# -- mutations ---------------------------------------------------------------

_BIG = (0, 1, 7, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 32, 1 << 40, (1 << 63) - 1, 1 << 63, (1 << 64) - 1)


def _truncate(rng: random.Random, data: bytes) -> bytes:
    return data[: rng.randrange(0, max(1, len(data)))]


def _bitflip(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _fill(value: int) -> Callable[[random.Random, bytes], bytes]:
    def fill(rng: random.Random, data: bytes) -> bytes:
        n = rng.choice((1, 4, 8, 16, 64, 256, 1024))
        i = rng.randrange(len(data))
        return data[:i] + bytes([value]) * min(n, len(data) - i) + data[i + n :]

    return fill


def _mcap_records(data: bytes, start: int = 8) -> list[tuple[int, int, int]]:
    """Top-level MCAP records ``(opcode, start, end)`` as far as they parse."""
    out, pos = [], start
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + n
        if end > len(data):
            break
        out.append((op, pos, end))
        pos = end
    return out


def _bag_records(data: bytes) -> list[tuple[int, int, int, int]]:
    """ROS 1 bag records ``(op, start, data_len_pos, end)`` after the version line."""
    pos = data.find(b"\n") + 1
    out = []
    while pos > 0 and pos + 4 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        hdr_end = pos + 4 + hlen
        if hdr_end + 4 > len(data):
            break
        header = data[pos + 4 : hdr_end]
        k = header.find(b"op=")
        op = header[k + 3] if k >= 0 and k + 3 < len(header) else -1
        (dlen,) = struct.unpack_from("<I", data, hdr_end)
        end = hdr_end + 4 + dlen
        if end > len(data):
            break
        out.append((op, pos, hdr_end, end))
        pos = end
    return out


def _length_field(rng: random.Random, data: bytes) -> bytes:
    """Overwrite one record's length field with an implausible value."""
    b = bytearray(data)
    value = rng.choice(_BIG) if rng.random() < 0.7 else rng.randrange(1 << 16)
    if data.startswith(b"\x89MCAP"):
        recs = _mcap_records(data)
        if recs:
            _, pos, _ = rng.choice(recs)
            struct.pack_into("<Q", b, pos + 1, value)
            return bytes(b)
    elif data.startswith(b"#ROSBAG"):
        recs = _bag_records(data)
        if recs:
            _, pos, dpos, _ = rng.choice(recs)
            struct.pack_into("<I", b, rng.choice((pos, dpos)), value & 0xFFFFFFFF)
            return bytes(b)
    i = rng.randrange(max(1, len(b) - 8))
    struct.pack_into("<Q", b, i, value)
    return bytes(b)


def _chunk_spans(data: bytes) -> list[tuple[int, int]]:
    if data.startswith(b"\x89MCAP"):
        return [(s, e) for op, s, e in _mcap_records(data) if op == 6]
    if data.startswith(b"#ROSBAG"):
        return [(s, e) for op, s, _, e in _bag_records(data) if op == 5]
    return []


def _dup_chunk(rng: random.Random, data: bytes) -> bytes:
    spans = _chunk_spans(data)
    if not spans:
        return _bitflip(rng, data)
    s, e = rng.choice(spans)
    return data[:e] + data[s:e] + data[e:]


def _drop_chunk(rng: random.Random, data: bytes) -> bytes:
    spans = _chunk_spans(data)
    if not spans:
        return _truncate(rng, data)
    s, e = rng.choice(spans)
    return data[:s] + data[e:]


def _extreme_time(rng: random.Random, data: bytes) -> bytes:
    """Set message log times near the ends of the 64-bit range (uint64 in MCAP)."""
    b = bytearray(data)
    value = rng.choice(((1 << 63) - 1, 1 << 63, (1 << 64) - 1, (1 << 64) - 2, 0, 1))
    if data.startswith(b"\x89MCAP"):
        msgs = [s for op, s, _ in _mcap_records(data) if op == 5]
        for op, s, _e in _mcap_records(data):
            if op == 6:  # messages inside uncompressed chunks
                (clen,) = struct.unpack_from("<I", data, s + 9 + 28)
                if data[s + 9 + 32 : s + 9 + 32 + clen] == b"":
                    msgs += [r for o, r, _ in _mcap_records(data, s + 9 + 32 + clen + 8) if o == 5]
        for s in rng.sample(msgs, min(len(msgs), rng.randint(1, 3))):
            if s + 9 + 14 + 8 <= len(b):
                struct.pack_into("<Q", b, s + 9 + 6, value)
        return bytes(b)
    i = rng.randrange(max(1, len(b) - 8))
    struct.pack_into("<Q", b, i, value)
    return bytes(b)


def _sqlite_page(rng: random.Random, data: bytes) -> bytes:
    if not data.startswith(b"SQLite format 3\x00"):
        return _fill(0)(rng, data)
    (size,) = struct.unpack_from(">H", data, 16)
    size = 65536 if size == 1 else size
    pages = max(1, len(data) // size)
    p = rng.randrange(pages)
    junk = bytes(rng.randrange(256) for _ in range(size)) if rng.random() < 0.5 else bytes(size)
    return data[: p * size] + junk[: len(data) - p * size] + data[(p + 1) * size :]


MUTATIONS: dict[str, Callable[[random.Random, bytes], bytes]] = {
    "truncate": _truncate,
    "bitflip": _bitflip,
    "zero-range": _fill(0),
    "ff-range": _fill(0xFF),
    "length-field": _length_field,
    "dup-chunk": _dup_chunk,
    "drop-chunk": _drop_chunk,
    "extreme-time": _extreme_time,
    "sqlite-page": _sqlite_page,
}
SQLITE_OPS = ("blob",)
FOLDER_OPS = ("metadata",)


def _blob(rng: random.Random, db: Path) -> None:
    con = sqlite3.connect(db)
    try:
        ids = [r[0] for r in con.execute("SELECT id FROM messages")]
        for rid in rng.sample(ids, min(len(ids), rng.randint(1, 3))):
            how = rng.randrange(4)
            if how == 0:
                con.execute(
                    "UPDATE messages SET data = substr(data, 1, ?) WHERE id = ?",
                    (rng.randrange(40), rid),
                )
            elif how == 1:
                con.execute(
                    "UPDATE messages SET data = randomblob(?) WHERE id = ?",
                    (rng.randrange(1, 400), rid),
                )
            elif how == 2:
                con.execute("UPDATE messages SET data = 'text' WHERE id = ?", (rid,))
            else:
                con.execute(
                    "UPDATE messages SET timestamp = ? WHERE id = ?",
                    (rng.choice((-(1 << 63), (1 << 63) - 1, -1)), rid),
                )
        con.commit()
    finally:
        con.close()


def _metadata(rng: random.Random, meta: Path) -> None:
    text = meta.read_text()
    how = rng.randrange(6)
    if how == 0:
        text = text.replace("message_count: ", f"message_count: {rng.randrange(1000)}", 1)
    elif how == 1:
        text = text[: rng.randrange(len(text))]
    elif how == 2:
        text = text.replace("storage_identifier: ", "storage_identifier: x", 1)
    elif how == 3:
        text = text.replace("relative_file_paths:", "relative_file_paths: [missing.mcap]\nx:", 1)
    elif how == 4:
        text = text.replace("type: ", "type: bogus_msgs/msg/", 1)
    else:
        text = "[: not yaml {{"
    meta.write_text(text)


@dataclass(frozen=True, slots=True)
class Mutant:
    kind: str
    op: str
    path: Path


def mutants(seeds: dict[str, Path], out: Path, count: int, seed: int) -> Iterator[Mutant]:
    """``count`` mutants (round-robin over formats, random operation), written under ``out``."""
    rng = random.Random(seed)
    kinds = sorted(seeds)
    for n in range(count):
        kind = kinds[n % len(kinds)]
        src = seeds[kind]
        folder = src.is_dir()
        ops = list(MUTATIONS)
        if kind.endswith("db3") or kind == "ros2-bag-sqlite":
            ops += list(SQLITE_OPS)
        if folder:
            ops += list(FOLDER_OPS)
        op = rng.choice(ops)
        dst = out / f"m{n:06d}{'' if folder else src.suffix}"
        if folder:
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(src, dst)
            if op == "metadata":
                _metadata(rng, dst / "metadata.yaml")
                yield Mutant(kind, op, dst)
                continue
            target = next(p for p in sorted(dst.iterdir()) if p.suffix in (".db3", ".mcap"))
        else:
            target = dst
            shutil.copyfile(src, dst)
        if op == "blob":
            _blob(rng, target)
        else:
            target.write_bytes(MUTATIONS[op](rng, target.read_bytes()))
        yield Mutant(kind, op, dst)
