"""What a scan would see of each camera, planned without scanning.

``plan_coverage`` opens nothing new: given an open log it builds the describe
context, asks the describer for its per-camera links, picks the frames the
sampler would pick (``select``: message times -> chosen indices, the caller
passes the sampler's rule, e.g. ``logs.select_sample_indices`` at 2 Hz; only
their headers are decoded, no image), and matches them exactly as a scan does.
``logscan info`` prints it, so a user sees an unmatched camera before scanning.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from logscan.describe.base import (
    VISION_INFO_SUFFIX,
    DescribeContext,
    Describer,
    field_of,
    load_context,
    stamp_to_ns,
)
from logscan.errors import LogscanError
from logscan.records import Frame, PerceptionLink

_PIXEL = np.zeros((1, 1, 3), dtype=np.uint8)


@dataclass(frozen=True, slots=True)
class CameraCoverage:
    """One camera's planned description coverage at the sampling rate."""

    link: PerceptionLink
    sampled: int
    described: int = 0
    empty: int = 0
    unmatched: int = 0
    no_source: int = 0

    @property
    def camera(self) -> str:
        return self.link.camera

    @property
    def observed(self) -> int:
        return self.described + self.empty

    @property
    def coverage(self) -> float | None:
        """Observed share of the sampled frames (``None`` for a camera with no frames)."""
        return self.observed / self.sampled if self.sampled else None

    def as_dict(self) -> dict[str, Any]:
        link = self.link
        return {
            "camera": link.camera,
            "perception_topic": link.topic,
            "source": link.source,
            "association": link.association,
            "match_by": link.match_by,
            "lag_ms": None if link.lag_ns is None else link.lag_ns / 1e6,
            "tolerance_ms": link.tolerance_ns / 1e6,
            "sampled": self.sampled,
            "described": self.described,
            "empty": self.empty,
            "unmatched": self.unmatched,
            "no_source": self.no_source,
            "coverage": self.coverage,
            "warnings": list(link.warnings),
        }


Select = Callable[[np.ndarray], Any]


def _sampled_frames(log: Any, camera: str, times: Any, select: Select) -> list[Frame]:
    """The frames the sampler would pick, with their header stamps and no pixels."""
    t = np.asarray(times, dtype=np.int64)
    idx = [int(i) for i in select(t)] if t.size else []
    stamps: dict[int, int | None] = {}
    try:
        for i, raw in log.fetch(camera, idx):
            if isinstance(raw, LogscanError):  # an unreadable message: the sampler counts it
                continue
            try:
                msg = log.decode(raw)
            except LogscanError:
                continue
            header = field_of(msg, "header")
            stamps[int(i)] = stamp_to_ns(
                field_of(header, "stamp") if header is not None else field_of(msg, "timestamp")
            )
    except (LogscanError, OSError):
        pass
    return [
        Frame(str(log.path), camera, int(t[i]), _PIXEL, f"plan:{i}", stamps.get(i)) for i in idx
    ]


def plan_coverage(
    log: Any,
    describer: Describer,
    *,
    select: Select,
    context: DescribeContext | None = None,
) -> tuple[CameraCoverage, ...]:
    """Per camera of an open log: its perception link and the coverage a scan would get."""
    context = context if context is not None else load_context(log)
    links = describer.links(context)
    out = []
    for link in links:
        times = context.camera_times.get(link.camera)
        if times is None:
            try:
                times = log.message_times(link.camera)
            except (LogscanError, OSError):
                times = []
        frames = _sampled_frames(log, link.camera, times, select)
        if link.association == "model" or not frames:
            out.append(CameraCoverage(link, len(frames), described=len(frames)))
            continue
        counts = {"described": 0, "empty": 0, "unmatched": 0, "no_source": 0}
        for desc in describer.describe(frames, context):
            counts[desc.state] += 1
        out.append(CameraCoverage(link, len(frames), **counts))
    return tuple(out)


def vision_infos(context: DescribeContext) -> list[str]:
    """One line per logged ``vision_msgs/VisionInfo``: the pipeline and its database version."""
    lines = []
    kinds = {t.name: t.msgtype for t in context.info.topics}
    for topic, msgs in context.messages.items():
        if topic in kinds and not kinds[topic].endswith(VISION_INFO_SUFFIX):
            continue  # (a perception topic is not read again for this)
        last = None
        for m in msgs:  # the latest one is the pipeline's state
            last = m
        if last is None or not last.msgtype.endswith(VISION_INFO_SUFFIX):
            continue
        method = field_of(last.data, "method", default="") or "?"
        version = field_of(last.data, "database_version", default="?")
        location = field_of(last.data, "database_location", default="")
        note = (
            f"; labels at {str(location)!r} (a parameter-server entry a log does not hold: "
            "give a labels file)"
            if location
            else ""
        )
        lines.append(f"{topic}: method {str(method)!r}, database version {version}{note}")
    return lines


__all__ = ["CameraCoverage", "plan_coverage", "vision_infos"]
