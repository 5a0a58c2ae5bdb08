"""The ``annotations`` describer: the autonomy stack's own logged perception.

Reads ``vision_msgs/Detection2DArray`` (ROS 2 and ROS 1 layouts),
``foxglove.ImageAnnotations``, JSON perception on ``std_msgs/String`` and the
manipulation ``/scene/objects`` + ``/task`` topics, and matches each sampled
frame to the nearest message by stamp (header stamp / ``stamp_ns``, else log
time) within a tolerance. A frame with no message in tolerance gets an explicit
empty description, never a silent skip.
"""

from __future__ import annotations

import bisect
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from logscan.describe.base import (
    DescribeContext,
    as_sequence,
    check_lengths,
    clean_text,
    field_of,
    json_payload,
    stamp_to_ns,
)
from logscan.errors import DescribeError
from logscan.records import Box, Frame, LogInfo, Message, SceneDescription, SceneObject

_TASK_RE = re.compile(
    r"\b(?:put|place|move|pick)\b.*?\b(?:the\s+)?(?P<block>[a-z]+)\s+blocks?\b.*?"
    r"\b(?:in|into|on)\s+(?:a|an|the)?\s*(?P<bowl>[a-z]+)\s+bowls?\b",
    re.IGNORECASE,
)


@dataclass(frozen=True, slots=True)
class Annotation:
    """One parsed perception message: when it applies and what it saw."""

    stamp_ns: int | None
    log_time_ns: int
    objects: tuple[SceneObject, ...]
    context: Mapping[str, str] = field(default_factory=dict)
    camera: str | None = None  # the camera topic it describes, where the message says


def parse_task_colors(instruction: str) -> dict[str, str]:
    """Block and bowl colours from an instruction like ``put the red blocks in a gray bowl``."""
    m = _TASK_RE.search(instruction or "")
    if not m:
        return {}
    return {"block_color": m.group("block").lower(), "bowl_color": m.group("bowl").lower()}


def _float(value: Any) -> float | None:
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def _box(value: Any) -> Box | None:
    seq = as_sequence(value)
    if len(seq) != 4:
        return None
    vals = [_float(v) for v in seq]
    if any(v is None for v in vals):
        return None
    x0, y0, x1, y1 = (float(v) for v in vals)  # type: ignore[arg-type]
    return (x0, y0, x1, y1)


def parse_detection_array(message: Message) -> Annotation:
    """``vision_msgs/Detection2DArray``: ROS 2 (hypothesis.class_id, center.position) or ROS 1."""
    data = message.data
    objects = []
    for det in as_sequence(field_of(data, "detections")):
        results = as_sequence(field_of(det, "results"))
        label: Any = ""
        score = None
        if results:
            best = results[0]
            label = field_of(best, "hypothesis.class_id", "class_id", "id", default="")
            score = _float(field_of(best, "hypothesis.score", "score"))
        predicate = field_of(det, "id", default="")
        if not isinstance(predicate, str):
            predicate = ""
        bbox = field_of(det, "bbox")
        box = None
        if bbox is not None:
            cx = _float(field_of(bbox, "center.position.x", "center.x"))
            cy = _float(field_of(bbox, "center.position.y", "center.y"))
            sx = _float(field_of(bbox, "size_x"))
            sy = _float(field_of(bbox, "size_y"))
            if None not in (cx, cy, sx, sy):
                assert cx is not None and cy is not None and sx is not None and sy is not None
                box = (cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2)
        text = clean_text(label)
        if text:
            objects.append(SceneObject(text, clean_text(predicate), box, score))
    stamp = stamp_to_ns(field_of(data, "header.stamp"))
    if stamp is None:
        dets = as_sequence(field_of(data, "detections"))
        stamp = stamp_to_ns(field_of(dets[0], "header.stamp")) if dets else None
    return Annotation(stamp, message.log_time_ns, tuple(objects))


def _split_annotation_text(text: str) -> tuple[str, str, float | None]:
    """``label | predicate | score`` (any trailing parts optional)."""
    parts = [p.strip() for p in text.split("|")]
    label = parts[0]
    predicate = parts[1] if len(parts) > 1 else ""
    score = _float(parts[2]) if len(parts) > 2 else None
    return label, predicate, score


def parse_image_annotations(message: Message) -> Annotation:
    """``foxglove.ImageAnnotations``: one object per text; box from the matching points."""
    data = message.data
    texts = as_sequence(field_of(data, "texts"))
    shapes: list[Box] = []
    for pts in as_sequence(field_of(data, "points")):
        xy: list[tuple[float, float]] = []
        for p in as_sequence(field_of(pts, "points")):
            x, y = _float(field_of(p, "x")), _float(field_of(p, "y"))
            if x is not None and y is not None:
                xy.append((x, y))
        if xy:
            xs, ys = [x for x, _ in xy], [y for _, y in xy]
            shapes.append((min(xs), min(ys), max(xs), max(ys)))
    objects = []
    stamps = []
    for i, t in enumerate(texts):
        label, predicate, score = _split_annotation_text(
            clean_text(field_of(t, "text", default=""))
        )
        if not label:
            continue
        px = _float(field_of(t, "position.x"))
        py = _float(field_of(t, "position.y"))
        box: Box | None = None
        if len(shapes) == len(texts):
            box = shapes[i]
        elif px is not None and py is not None:
            near = [
                s for s in shapes if s[0] - 2 <= px <= s[2] + 2 and s[1] - 40 <= py <= s[3] + 40
            ]
            box = near[0] if near else None
        objects.append(SceneObject(label, predicate, box, score))
        stamps.append(stamp_to_ns(field_of(t, "timestamp")))
    stamp = next((s for s in stamps if s is not None), None)
    return Annotation(stamp, message.log_time_ns, tuple(objects))


def parse_json_objects(message: Message) -> Annotation:
    """JSON perception or manipulation scene: ``{"stamp_ns", "objects": [...], ...}``."""
    payload = json_payload(message)
    if not isinstance(payload, Mapping):
        return Annotation(None, message.log_time_ns, ())
    objects = []
    for obj in as_sequence(payload.get("objects")):
        if not isinstance(obj, Mapping):
            continue
        label = clean_text(obj.get("label", ""))
        if not label:
            continue
        attrs = {}
        if obj.get("description"):
            attrs["description"] = clean_text(obj["description"])
        if "distractor" in obj:
            attrs["distractor"] = "true" if obj.get("distractor") else "false"
        objects.append(
            SceneObject(
                label,
                clean_text(obj.get("predicate", "")),
                _box(obj.get("box")),
                _float(obj.get("score")),
                attrs,
            )
        )
    context = {k: clean_text(payload[k]) for k in ("block_color", "bowl_color") if payload.get(k)}
    stamp = payload.get("stamp_ns")
    stamp_ns = (
        int(stamp) if isinstance(stamp, (int, float)) and not isinstance(stamp, bool) else None
    )
    camera = payload.get("camera")
    return Annotation(
        stamp_ns,
        message.log_time_ns,
        tuple(objects),
        context,
        camera if isinstance(camera, str) and camera else None,
    )


def parse_annotation(message: Message) -> Annotation:
    """Dispatch on the message type; an unknown type raises :class:`DescribeError`."""
    t = message.msgtype
    if t.endswith("Detection2DArray"):
        return parse_detection_array(message)
    if t.endswith("ImageAnnotations"):
        return parse_image_annotations(message)
    if t.endswith("String") or "json" in t.lower() or isinstance(json_payload(message), Mapping):
        return parse_json_objects(message)
    raise DescribeError(f"{message.topic!r}: cannot read annotations of type {t!r}")


def readable(msgtype: str) -> bool:
    """Whether :func:`parse_annotation` reads messages of this type."""
    return (
        msgtype.endswith(("Detection2DArray", "ImageAnnotations", "String"))
        or "json" in msgtype.lower()
    )


def choose_topic(info: LogInfo, topic: str | None = None) -> str:
    """The annotation topic: ``topic`` if given, else a non-noisy perception topic, else scene.

    Only topics of a readable type are chosen by default (3-D ``SceneUpdate`` is not).
    """
    names = {t.name for t in info.topics}
    if topic is not None:
        if topic not in names:
            raise DescribeError(f"{info.path!r}: annotation topic {topic!r} is not in the log")
        return topic
    perception = tuple(t for t in info.topics_with_role("perception") if readable(t.msgtype))
    clean = [t for t in perception if "noisy" not in t.name]
    for group in (clean, perception, info.topics_with_role("scene")):
        if group:
            return group[0].name
    raise DescribeError(
        f"{info.path!r}: no perception or scene topic to describe from (set option 'topic')"
    )


class _Index:
    """Annotations sorted by a time key for nearest lookup."""

    def __init__(self, items: list[tuple[int, Annotation]]) -> None:
        items.sort(key=lambda kv: kv[0])
        self.keys = [k for k, _ in items]
        self.items = [a for _, a in items]

    def nearest(self, t: int, tolerance_ns: int) -> Annotation | None:
        i = bisect.bisect_left(self.keys, t)
        best: tuple[int, Annotation] | None = None
        for j in (i - 1, i):
            if 0 <= j < len(self.keys):
                d = abs(self.keys[j] - t)
                if d <= tolerance_ns and (best is None or d < best[0]):
                    best = (d, self.items[j])
        return best[1] if best else None


class AnnotationsDescriber:
    """Describe frames from the perception the robot itself logged.

    ``topic``: which topic (default chosen by :func:`choose_topic`);
    ``tolerance_ms``: the largest stamp gap for a match; ``task_topic``: the
    instruction topic for manipulation context (default: the ``task`` role).
    """

    name: ClassVar[str] = "annotations"

    def __init__(
        self,
        topic: str | None = None,
        tolerance_ms: float = 100.0,
        task_topic: str | None = None,
    ) -> None:
        if tolerance_ms < 0:
            raise DescribeError(f"annotations: tolerance_ms must be >= 0, got {tolerance_ms!r}")
        self.topic = topic or None  # "" (config default) means: choose
        self.tolerance_ns = int(tolerance_ms * 1e6)
        self.task_topic = task_topic

    def describe(self, frames: Sequence[Frame], context: DescribeContext) -> list[SceneDescription]:
        """One description per frame: the nearest annotation in tolerance, else empty."""
        topic = choose_topic(context.info, self.topic)
        messages = context.messages.get(topic, ())
        anns = [parse_annotation(m) for m in messages]
        indexes: dict[str, tuple[_Index, _Index]] = {}
        tasks = self._tasks(context)
        out = []
        for frame in frames:
            if frame.topic not in indexes:
                mine = [a for a in anns if a.camera in (None, frame.topic)]
                indexes[frame.topic] = (
                    _Index([(a.stamp_ns, a) for a in mine if a.stamp_ns is not None]),
                    _Index([(a.log_time_ns, a) for a in mine]),
                )
            by_stamp, by_log = indexes[frame.topic]
            if frame.stamp_ns is not None and by_stamp.keys:
                ann = by_stamp.nearest(frame.stamp_ns, self.tolerance_ns)
            else:
                ann = by_log.nearest(frame.t_ns, self.tolerance_ns)
            ctx: dict[str, str] = {}
            task = _task_at(tasks, frame.t_ns)
            if task:
                ctx["task"] = task
                ctx.update(parse_task_colors(task))
            if ann is not None:
                ctx.update(ann.context)
            objects = ann.objects if ann is not None else ()
            out.append(SceneDescription(objects, self.name, ctx, frame.t_ns))
        check_lengths(self.name, frames, out)
        return out

    def _tasks(self, context: DescribeContext) -> list[tuple[int, str]]:
        names = (
            [self.task_topic]
            if self.task_topic
            else [t.name for t in context.info.topics_with_role("task")]
        )
        tasks = []
        for name in names:
            for m in context.messages.get(name, ()):
                text = field_of(m.data, "data", default=m.data)
                if isinstance(text, (bytes, bytearray)):
                    text = bytes(text).decode("utf-8", "replace")
                if isinstance(text, str) and text.strip():
                    tasks.append((m.log_time_ns, clean_text(text, 500)))
        tasks.sort(key=lambda kv: kv[0])
        return tasks


def _task_at(tasks: list[tuple[int, str]], t_ns: int) -> str | None:
    """The latest instruction at or before ``t_ns`` (the first one before any was sent)."""
    if not tasks:
        return None
    i = bisect.bisect_right([t for t, _ in tasks], t_ns)
    return tasks[max(i - 1, 0)][1]


__all__ = [
    "Annotation",
    "AnnotationsDescriber",
    "choose_topic",
    "parse_annotation",
    "parse_task_colors",
]
