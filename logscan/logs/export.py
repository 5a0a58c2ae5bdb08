"""Batch helpers behind ``logscan info`` and ``logscan frames``.

``read_infos`` opens every log under a path and never stops at a bad one: each
failure becomes one line naming the file and the cause. ``export_frames`` writes
the sampled frames of a log as image files named by timestamp plus an
``index.csv`` (topic, t_ns, file), which makes the sampling checkable from outside.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from logscan._io import atomic_write_text, background_writes
from logscan.errors import LogReadError, LogscanError
from logscan.logs.base import LogReader
from logscan.logs.discover import find_logs, open_log
from logscan.records import LogInfo

if TYPE_CHECKING:  # the sampler (and the image decoder, cv2) load only for ``logscan frames``
    from logscan.logs.sampling import SampleStats, TimeSource
    from logscan.logs.video_stream import StreamInfo


@dataclass(frozen=True, slots=True)
class InfoResult:
    """One log's discovery result: its info, or the one-line reason it could not be read."""

    path: Path
    info: LogInfo | None
    error: str | None = None
    #: Per video camera: codec, size, rate and GOP (none for image cameras).
    video: tuple[StreamInfo, ...] = ()


def read_infos(root: Path | str) -> list[InfoResult]:
    """Open every log under ``root`` and collect its :class:`LogInfo` or its error."""
    out: list[InfoResult] = []
    for path in find_logs(root):
        try:
            with open_log(path) as log:
                out.append(InfoResult(path, log.info, video=_streams(log)))
        except LogscanError as err:
            out.append(InfoResult(path, None, str(err)))
        except Exception as err:  # a reader bug must not end the batch either
            out.append(
                InfoResult(path, None, f"{str(path)!r}: unexpected {type(err).__name__}: {err}")
            )
    return out


def _streams(log: LogReader) -> tuple[StreamInfo, ...]:
    from logscan.logs.video_codecs import MAYBE_VIDEO_TYPES, VIDEO_TYPES
    from logscan.logs.video_stream import stream_info

    kinds = VIDEO_TYPES | MAYBE_VIDEO_TYPES
    cams = [t.name for t in log.info.topics_with_role("camera") if t.msgtype in kinds]
    found = (stream_info(log, c) for c in cams)
    return tuple(s for s in found if s is not None)


@dataclass(slots=True)
class ExportResult:
    """What ``export_frames`` wrote, and per topic what went wrong (one line each)."""

    index: Path
    files: int = 0
    stats: list[SampleStats] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


#: Longest directory name built from a topic (file systems allow 255 bytes).
_SLUG_MAX = 80
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def topic_slug(topic: str, taken: Collection[str] = ()) -> str:
    """A safe, unique directory name for a topic (``/camera/front/image`` -> ``camera_front_image``).

    Anything but letters, digits, ``.``, ``_`` and ``-`` (``/``, NUL, spaces...)
    becomes ``_``; a leading dot is dropped; a name longer than 80 characters, or
    one already in ``taken``, gets a short hash of the topic so it stays unique.
    """
    slug = _UNSAFE.sub("_", topic.strip("/")).lstrip(".") or "root"
    tag = hashlib.sha1(topic.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    if len(slug) > _SLUG_MAX:
        slug = f"{slug[:_SLUG_MAX]}-{tag}"
    if slug in taken:
        slug = f"{slug}-{tag}"
    return slug


def corrupt_summary(
    log_path: Path | str, stats: Sequence[SampleStats], first: int = 3
) -> str | None:
    """One line for a log's corrupt frames: count per topic, first timestamps, first reason."""
    bad = [st for st in stats if st.corrupt]
    if not bad:
        return None
    parts = []
    for st in bad:
        times = ", ".join(str(t) for t, _ in st.corrupt[:first])
        more = ", ..." if len(st.corrupt) > first else ""
        parts.append(f"{st.topic}: {len(st.corrupt)} at t_ns {times}{more}")
    total = sum(len(st.corrupt) for st in bad)
    reason = bad[0].corrupt[0][1].replace("\n", " ")
    return (
        f"{str(log_path)!r}: skipped {total} corrupt frame(s) ({'; '.join(parts)}); first: {reason}"
    )


def export_frames(
    log_path: Path | str,
    out_dir: Path | str,
    topics: Sequence[str] | None = None,
    rate_hz: float = 2.0,
    time_source: TimeSource = "log",
) -> ExportResult:
    """Write the ``rate_hz`` sample of each camera topic (all cameras if ``topics`` is None).

    A topic that fails to read, or yields no good frame, is an entry in
    ``errors``; the other topics are still written, and so is ``index.csv``.
    Compressed frames are written as they were logged (checked, never re-encoded), raw
    ones as PNG; the files are written on a background thread while the next frames
    are read.
    """
    from logscan.logs.sampling import SampleStats, sample_encoded

    out = Path(out_dir)
    result = ExportResult(index=out / "index.csv")
    rows: list[tuple[str, int, str]] = []
    with open_log(log_path) as log, background_writes() as write:
        result.warnings = list(log.info.warnings)
        cameras = [t.name for t in log.info.topics_with_role("camera")]
        wanted = list(topics) if topics else cameras
        known = {t.name for t in log.info.topics}
        slugs: set[str] = set()
        for topic in wanted:
            if topic not in known:
                raise LogReadError(
                    f"{str(log_path)!r}: no topic {topic!r} (cameras: {', '.join(cameras) or 'none'})"
                )
            slug = topic_slug(topic, slugs)
            slugs.add(slug)
            stats = SampleStats()
            result.stats.append(stats)
            names: set[str] = set()
            try:
                for frame in sample_encoded(log, topic, rate_hz, time_source, stats):
                    ext = "jpg" if frame.format == "jpeg" else "png"
                    name, k = f"{frame.t_ns}.{ext}", 1
                    while name in names:  # header-time sampling may pick equal log times
                        name, k = f"{frame.t_ns}-{k}.{ext}", k + 1
                    names.add(name)
                    write(out / slug / name, frame.data)
                    rows.append((topic, frame.t_ns, f"{slug}/{name}"))
            except LogReadError as err:
                result.errors.append(str(err))
                continue
            result.warnings.extend(stats.notes)
            if stats.sampled == 0:
                result.errors.append(
                    f"{str(log_path)!r}: camera {topic!r} has no good frame "
                    f"({stats.messages} messages, {stats.skipped} corrupt)"
                )
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["topic", "t_ns", "file"])
    writer.writerows(rows)
    atomic_write_text(result.index, buf.getvalue())
    result.files = len(rows)
    return result


__all__ = [
    "ExportResult",
    "InfoResult",
    "corrupt_summary",
    "export_frames",
    "read_infos",
    "topic_slug",
]
