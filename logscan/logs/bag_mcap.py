"""ROS 2 bag folders with MCAP storage, read by logscan's own MCAP reader.

rosbag2 writes such a bag as a folder: ``metadata.yaml`` plus one ``.mcap`` per
split (``<bag>_0.mcap``, ``<bag>_1.mcap``...). Each file is opened with
:class:`~logscan.logs.mcap_reader.McapLog` (the index path: summary, message
indexes, direct fetches), never passed through rosbags: the definitions come
from the MCAP schemas, or, where a bag stored none, from the types that
``metadata.yaml`` names and logscan's type store. What was read is compared
with the message counts ``metadata.yaml`` claims; a difference is a warning.
A folder of split files whose ``metadata.yaml`` is missing or unreadable is
still one log, its files ordered by start time, with a warning.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logscan.errors import LogReadError
from logscan.logs.base import RawMessage, ReaderBase, one_line
from logscan.logs.mcap_reader import McapLog
from logscan.logs.split import split_parts
from logscan.records import LogInfo, TopicInfo


@dataclass(frozen=True, slots=True)
class BagMetadata:
    """The parts of a rosbag2 ``metadata.yaml`` that reading and checking need."""

    storage: str
    files: tuple[str, ...]
    compression_mode: str
    message_count: int | None
    topic_counts: dict[str, int] = field(default_factory=dict)
    topic_types: dict[str, str] = field(default_factory=dict)


def _int(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else None


def read_metadata(folder: Path) -> BagMetadata:
    """Parse ``folder/metadata.yaml``; raise :class:`LogReadError` with one line if unusable."""
    import yaml  # PyYAML with libyaml: C, where rosbags' ruamel.yaml is pure Python

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    path = folder / "metadata.yaml"
    try:
        text = path.read_bytes()
        if len(text) > 64 << 20:
            raise ValueError(f"{len(text)} bytes is too large for a metadata.yaml")
        doc = yaml.load(text, Loader=loader)  # a safe loader
    except (OSError, ValueError, yaml.YAMLError, RecursionError) as err:
        raise LogReadError(f"{str(path)!r}: unreadable metadata.yaml: {one_line(err)}") from err
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise LogReadError(f"{str(path)!r}: no rosbag2_bagfile_information section")
    files = info.get("relative_file_paths")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise LogReadError(f"{str(path)!r}: relative_file_paths is not a list of file names")
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for entry in info.get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
        name = meta.get("name") if isinstance(meta, dict) else None
        if not isinstance(meta, dict) or not isinstance(name, str):
            continue
        n = _int(entry.get("message_count"))
        if n is not None:
            counts[name] = counts.get(name, 0) + n
        if isinstance(meta.get("type"), str):
            types[name] = meta["type"]
    return BagMetadata(
        storage=str(info.get("storage_identifier") or ""),
        files=tuple(files),
        compression_mode=str(info.get("compression_mode") or ""),
        message_count=_int(info.get("message_count")),
        topic_counts=counts,
        topic_types=types,
    )


def count_warnings(path: Path, meta: BagMetadata, topics: Sequence[TopicInfo]) -> list[str]:
    """Where what was read differs from what ``metadata.yaml`` claims, one line each."""
    read = {t.name: t.count for t in topics}
    out = []
    for name in sorted(set(meta.topic_counts) | set(read)):
        claimed, got = meta.topic_counts.get(name), read.get(name, 0)
        if claimed is not None and claimed != got:
            out.append(
                f"{str(path)!r}: metadata.yaml says {claimed} messages on {name!r}, read {got}"
            )
    total = sum(read.values())
    if meta.message_count is not None and meta.message_count != total and not out:
        out.append(f"{str(path)!r}: metadata.yaml says {meta.message_count} messages, read {total}")
    return out


class McapBag(ReaderBase):
    """A ROS 2 bag folder of ``.mcap`` files, read as one log (format ``ros2-bag``)."""

    def __init__(self, path: Path | str, parts: Sequence[Path] | None = None) -> None:
        """``parts``: the files to read when the folder has no usable ``metadata.yaml``."""
        self.path = Path(path)
        if not self.path.is_dir():
            raise LogReadError(f"{str(self.path)!r}: not a ROS 2 bag folder")
        self._given = list(parts or [])
        self._logs: list[McapLog] = []
        self._info: LogInfo | None = None
        self._times: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.indexed = False

    # -- lifecycle ----------------------------------------------------------
    def open(self) -> None:
        """Open every part (a broken part is a warning while another part reads)."""
        if self._info is not None:
            return
        warnings: list[str] = []
        meta: BagMetadata | None = None
        if self._given:
            files = self._given
            why = "no metadata.yaml"
            if (self.path / "metadata.yaml").is_file():
                try:
                    read_metadata(self.path)
                except LogReadError as err:
                    why = str(err)
            warnings.append(
                f"{str(self.path)!r}: {why}; read {len(files)} split files "
                f"({', '.join(p.name for p in files)}) as one bag ordered by start time"
            )
        else:
            meta = read_metadata(self.path)
            files = [self.path / f for f in meta.files]
        hints = meta.topic_types if meta else {}
        errors: list[str] = []
        for f in files:
            rel = Path(f).relative_to(self.path) if Path(f).is_relative_to(self.path) else None
            if rel is None or ".." in rel.parts:
                errors.append(f"{str(f)!r}: listed in metadata.yaml but outside the bag folder")
                continue
            if not f.is_file():
                errors.append(f"{str(f)!r}: listed in metadata.yaml but missing")
                continue
            log = McapLog(f, hints)
            try:
                log.open()
            except LogReadError as err:
                errors.append(str(err))
                continue
            self._logs.append(log)
        if not self._logs:
            first = errors[0] if errors else "metadata.yaml lists no files"
            raise LogReadError(f"{str(self.path)!r}: no readable bag file ({first})")
        warnings += [f"{str(self.path)!r}: skipped part: {e}" for e in errors]
        self._logs.sort(key=lambda lg: (lg.info.start_ns is None, lg.info.start_ns or 0))
        self.indexed = all(lg.indexed for lg in self._logs)
        self._info = self._make_info(meta, warnings)

    def close(self) -> None:
        for log in self._logs:
            log.close()
        self._logs = []
        self._times = {}
        self._info = None

    @property
    def info(self) -> LogInfo:
        if self._info is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        return self._info

    def _make_info(self, meta: BagMetadata | None, warnings: list[str]) -> LogInfo:
        merged: dict[str, list[Any]] = {}
        part_errors = [e for log in self._logs for e in log.info.errors]
        errors = part_errors if all(log.info.errors for log in self._logs) else []
        if not errors:  # some part is readable: the others' errors are warnings of the bag
            warnings += part_errors
        for log in self._logs:
            warnings += list(log.info.warnings)
            for t in log.info.topics:
                v = merged.setdefault(t.name, [t, 0, None, None])
                v[1] += t.count
                if t.start_ns is not None:
                    v[2] = t.start_ns if v[2] is None else min(v[2], t.start_ns)
                if t.end_ns is not None:
                    v[3] = t.end_ns if v[3] is None else max(v[3], t.end_ns)
        topics = tuple(
            TopicInfo(name, t.msgtype, n, lo, hi, t.role, t.encoding)
            for name, (t, n, lo, hi) in sorted(merged.items())
        )
        if meta is not None:
            warnings += count_warnings(self.path, meta, topics)
        starts = [t.start_ns for t in topics if t.start_ns is not None]
        ends = [t.end_ns for t in topics if t.end_ns is not None]
        return LogInfo(
            path=str(self.path),
            format="ros2-bag",
            start_ns=min(starts) if starts else None,
            end_ns=max(ends) if ends else None,
            topics=topics,
            warnings=tuple(warnings),
            errors=tuple(errors),
        )

    # -- reading ------------------------------------------------------------
    def _topic_logs(self, topic: str) -> list[int]:
        if self._info is None:
            raise LogReadError(f"{str(self.path)!r}: reader is not open")
        ks = [k for k, lg in enumerate(self._logs) if any(t.name == topic for t in lg.info.topics)]
        if not ks:
            raise LogReadError(f"{str(self.path)!r}: no topic {topic!r}")
        return ks

    def _merged_times(self, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A topic's times over all parts in time order, with each message's part and position."""
        hit = self._times.get(topic)
        if hit is None:
            ks = self._topic_logs(topic)
            per = [self._logs[k].message_times(topic) for k in ks]
            times = np.concatenate(per)
            part = np.concatenate(
                [np.full(len(t), k, dtype=np.int64) for k, t in zip(ks, per, strict=False)]
            )
            local = np.concatenate([np.arange(len(t), dtype=np.int64) for t in per])
            order = np.argsort(times, kind="stable")
            hit = self._times[topic] = (times[order], part[order], local[order])
        return hit

    def message_times(self, topic: str) -> np.ndarray:
        """Log times (``uint64`` ns) of a topic over every part, in time order."""
        return self._merged_times(topic)[0].copy()

    def fetch(
        self, topic: str, indices: Sequence[int]
    ) -> Iterator[tuple[int, RawMessage | LogReadError]]:
        """Yield ``(i, message)`` for positions in ``message_times(topic)``, part by part."""
        _, part, local = self._merged_times(topic)
        wanted = sorted({int(i) for i in indices})
        run: list[int] = []
        for j, i in enumerate(wanted):
            run.append(i)
            if j + 1 == len(wanted) or part[wanted[j + 1]] != part[i]:
                log = self._logs[int(part[run[0]])]
                back = {int(local[g]): g for g in run}
                for li, msg in log.fetch(topic, [int(local[g]) for g in run]):
                    yield back[li], msg
                run = []

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        """Undecoded messages of every part merged in log-time order."""
        wanted = list(topics) if topics is not None else None
        streams = [lg.raw_messages(wanted, start_ns, end_ns) for lg in self._logs]
        yield from heapq.merge(*streams, key=lambda r: r.log_time_ns)

    def decode(self, raw: RawMessage) -> Any:
        """Deserialise with the part that holds the message's channel."""
        for log in self._logs:
            if any(t.name == raw.topic for t in log.info.topics):
                return log.decode(raw)
        raise LogReadError(f"{str(self.path)!r}: no topic {raw.topic!r}")


__all__ = ["BagMetadata", "McapBag", "count_warnings", "read_metadata", "split_parts"]
