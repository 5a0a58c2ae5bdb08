"""Batch helpers behind ``logscan info`` and ``logscan frames``.

``read_infos`` opens every log under a path and never stops at a bad one: each
failure becomes one line naming the file and the cause. ``export_frames`` writes
the sampled frames of a log as image files named by timestamp plus an
``index.csv`` (topic, t_ns, file), which makes the sampling checkable from outside.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from logscan._io import atomic_write_bytes, atomic_write_text
from logscan.errors import LogReadError, LogscanError
from logscan.logs.discover import find_logs, open_log
from logscan.logs.sampling import SampleStats, TimeSource, sample_frames
from logscan.records import Frame, LogInfo


@dataclass(frozen=True, slots=True)
class InfoResult:
    """One log's discovery result: its info, or the one-line reason it could not be read."""

    path: Path
    info: LogInfo | None
    error: str | None = None


def read_infos(root: Path | str) -> list[InfoResult]:
    """Open every log under ``root`` and collect its :class:`LogInfo` or its error."""
    out: list[InfoResult] = []
    for path in find_logs(root):
        try:
            with open_log(path) as log:
                out.append(InfoResult(path, log.info))
        except LogscanError as err:
            out.append(InfoResult(path, None, str(err)))
        except Exception as err:  # a reader bug must not end the batch either
            out.append(
                InfoResult(path, None, f"{str(path)!r}: unexpected {type(err).__name__}: {err}")
            )
    return out


@dataclass(slots=True)
class ExportResult:
    """What ``export_frames`` wrote."""

    index: Path
    files: int = 0
    stats: list[SampleStats] = field(default_factory=list)


def topic_slug(topic: str) -> str:
    """A directory name for a topic (``/camera/front/image`` -> ``camera_front_image``)."""
    return topic.strip("/").replace("/", "_") or "root"


def _image_bytes(frame: Frame) -> tuple[bytes, str]:
    if frame.encoded is not None and frame.encoded_format in ("jpeg", "png"):
        return frame.encoded, "jpg" if frame.encoded_format == "jpeg" else "png"
    ok, buf = cv2.imencode(".png", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise LogReadError(
            f"{frame.log!r}: cannot encode frame {frame.topic} @ {frame.t_ns} as PNG"
        )
    return buf.tobytes(), "png"


def export_frames(
    log_path: Path | str,
    out_dir: Path | str,
    topics: Sequence[str] | None = None,
    rate_hz: float = 2.0,
    time_source: TimeSource = "log",
) -> ExportResult:
    """Write the ``rate_hz`` sample of each camera topic (all cameras if ``topics`` is None)."""
    out = Path(out_dir)
    result = ExportResult(index=out / "index.csv")
    rows: list[tuple[str, int, str]] = []
    with open_log(log_path) as log:
        cameras = [t.name for t in log.info.topics_with_role("camera")]
        wanted = list(topics) if topics else cameras
        known = {t.name for t in log.info.topics}
        for topic in wanted:
            if topic not in known:
                raise LogReadError(
                    f"{str(log_path)!r}: no topic {topic!r} (cameras: {', '.join(cameras) or 'none'})"
                )
            stats = SampleStats()
            for frame in sample_frames(log, topic, rate_hz, time_source, stats):
                data, ext = _image_bytes(frame)
                rel = f"{topic_slug(topic)}/{frame.t_ns}.{ext}"
                atomic_write_bytes(out / rel, data)
                rows.append((topic, frame.t_ns, rel))
            result.stats.append(stats)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["topic", "t_ns", "file"])
    writer.writerows(rows)
    atomic_write_text(result.index, buf.getvalue())
    result.files = len(rows)
    return result


__all__ = ["ExportResult", "InfoResult", "export_frames", "read_infos", "topic_slug"]
