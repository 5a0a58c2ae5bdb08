"""Perception messages as real stacks log them, read into scene objects.

Three families (see /work/shared/PERCEPTION.md and the README table):

* ``vision_msgs/Detection2DArray`` — ROS 2 (``hypothesis.class_id`` string,
  ``bbox.center.position``) and ROS 1 (``results[].id`` int64, ``bbox.center.x``).
  ``Detection2D.id`` (and a fork's ``tracking_id``) is a **track id**: kept as
  :attr:`SceneObject.track_id`, never part of the phrase. Numeric class ids are
  named by a label map (``[describe] labels``), else kept as the number and
  reported once per log.
* ``foxglove.ImageAnnotations`` — one object per text (``label score``,
  ``label (score)``, ``label: predicate``, ``label | predicate | score``); its box is
  the point loop nearest the text's position.
* JSON (``std_msgs/String`` or a JSON channel) — the common key spellings, plus
  dotted paths mapped in config (``[describe.annotations.json] label = "obj.type"``).

A message that cannot be read becomes an :class:`Annotation` with ``error`` set
(counted and reported by the describer), never a silent empty scene.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from logscan.describe.base import (
    as_sequence,
    clean_text,
    field_of,
    json_payload,
    stamp_to_ns,
)
from logscan.describe.fields import (
    BOX_FORMATS,
    JSON_KEYS,
    JsonMap,
    assign_boxes,
    load_labels,
    split_annotation_text,
    to_box,
    to_float,
)
from logscan.records import Box, Message, SceneObject

_MISSING = object()


@dataclass(frozen=True, slots=True)
class Annotation:
    """One parsed perception message: when it applies, for which camera, what it saw."""

    stamp_ns: int | None
    log_time_ns: int
    objects: tuple[SceneObject, ...]
    context: Mapping[str, str] = field(default_factory=dict)
    #: How the message names its camera (a topic, a short name or a frame id), if it does.
    camera: str | None = None
    #: ``header.frame_id`` of the message (or of its first detection), if any.
    frame_id: str | None = None
    #: Numeric class ids the label map did not name (kept as the number).
    unnamed_ids: tuple[str, ...] = ()
    #: Objects skipped because no label could be read from them.
    skipped_objects: int = 0
    #: Why the payload could not be read (the message then says nothing about the scene).
    error: str | None = None


#: A class label that is a number (a class id to look up in the label map).
_INTEGER = re.compile(r"-?\d+")


class Semantics:
    """Reads perception messages into :class:`Annotation` values with one label map."""

    def __init__(self, labels: Mapping[str, str] | None = None, json_map: JsonMap | None = None):
        self.labels = dict(labels or {})
        self.json_map = json_map or JsonMap()

    # -- labels ------------------------------------------------------------------------
    def label(self, value: Any, unnamed: list[str]) -> str:
        """A class label: a name as is; a numeric id named by the label map, else the number."""
        if isinstance(value, bool):
            value = str(value)
        if isinstance(value, (int, float)) and float(value).is_integer():
            value = str(int(value))
        text = clean_text(value)
        if _INTEGER.fullmatch(text):
            key = str(int(text))
            name = self.labels.get(key)
            if name:
                return name
            unnamed.append(key)
            return key
        return text

    # -- dispatch ----------------------------------------------------------------------
    def parse(self, message: Message) -> Annotation:
        """Parse one message; an unreadable payload comes back with ``error`` set."""
        t = message.msgtype
        try:
            if t.endswith("Detection2DArray"):
                return self.detection_array(message)
            if t.endswith("ImageAnnotations"):
                return self.image_annotations(message)
            return self.json(message)
        except Exception as err:  # a malformed payload of any shape: say so, go on
            return Annotation(
                None, message.log_time_ns, (), error=f"{type(err).__name__}: {err}"[:200]
            )

    # -- vision_msgs -----------------------------------------------------------------------
    def detection_array(self, message: Message) -> Annotation:
        data = message.data
        dets = as_sequence(field_of(data, "detections"))
        objects = []
        unnamed: list[str] = []
        skipped = 0
        for det in dets:
            results = as_sequence(field_of(det, "results"))
            best: Any = None
            best_score = float("-inf")
            for r in results:
                s = to_float(field_of(r, "hypothesis.score", "score"))
                if best is None or (s is not None and s > best_score):
                    best, best_score = r, (s if s is not None else float("-inf"))
            if best is None:
                skipped += 1
                continue
            raw_label = field_of(best, "hypothesis.class_id", "class_id", "id", default="")
            label = self.label(raw_label, unnamed)
            if not label:
                skipped += 1
                continue
            score = to_float(field_of(best, "hypothesis.score", "score"))
            track = field_of(det, "tracking_id", "id", default="")
            track_id = clean_text(track) if not isinstance(track, bool) else ""
            box = None
            bbox = field_of(det, "bbox")
            if bbox is not None:
                cx = to_float(field_of(bbox, "center.position.x", "center.x"))
                cy = to_float(field_of(bbox, "center.position.y", "center.y"))
                sx = to_float(field_of(bbox, "size_x"))
                sy = to_float(field_of(bbox, "size_y"))
                if None not in (cx, cy, sx, sy):
                    assert cx is not None and cy is not None and sx is not None and sy is not None
                    box = (cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2)
            objects.append(SceneObject(label, "", box, score, {}, track_id or None))
        stamp = stamp_to_ns(field_of(data, "header.stamp"))
        frame_id = clean_text(field_of(data, "header.frame_id", default="")) or None
        for det in dets:
            if stamp is None:
                stamp = stamp_to_ns(field_of(det, "header.stamp"))
            if frame_id is None:
                frame_id = clean_text(field_of(det, "header.frame_id", default="")) or None
        return Annotation(
            stamp,
            message.log_time_ns,
            tuple(objects),
            frame_id=frame_id,
            unnamed_ids=tuple(dict.fromkeys(unnamed)),
            skipped_objects=skipped,
        )

    # -- foxglove ----------------------------------------------------------------------
    def image_annotations(self, message: Message) -> Annotation:
        data = message.data
        texts = as_sequence(field_of(data, "texts"))
        shapes: list[Box] = []
        stamps: list[int | None] = []
        for pts in as_sequence(field_of(data, "points")):
            xy: list[tuple[float, float]] = []
            for p in as_sequence(field_of(pts, "points")):
                x, y = to_float(field_of(p, "x")), to_float(field_of(p, "y"))
                if x is not None and y is not None:
                    xy.append((x, y))
            stamps.append(stamp_to_ns(field_of(pts, "timestamp")))
            if xy:
                xs, ys = [x for x, _ in xy], [y for _, y in xy]
                shapes.append((min(xs), min(ys), max(xs), max(ys)))
        unnamed: list[str] = []
        parsed = []
        for t in texts:
            stamps.append(stamp_to_ns(field_of(t, "timestamp")))
            label, predicate, score = split_annotation_text(
                clean_text(field_of(t, "text", default=""))
            )
            label = self.label(label, unnamed) if label else ""
            if not label:
                continue
            pos = (to_float(field_of(t, "position.x")), to_float(field_of(t, "position.y")))
            parsed.append((label, predicate, score, pos))
        boxes = assign_boxes([p[3] for p in parsed], shapes, by_index=len(texts) == len(shapes))
        objects = tuple(
            SceneObject(label, predicate, box, score)
            for (label, predicate, score, _), box in zip(parsed, boxes, strict=True)
        )
        for c in as_sequence(field_of(data, "circles")):
            stamps.append(stamp_to_ns(field_of(c, "timestamp")))
        stamp = next((s for s in stamps if s is not None), None)
        return Annotation(
            stamp, message.log_time_ns, objects, unnamed_ids=tuple(dict.fromkeys(unnamed))
        )

    # -- JSON --------------------------------------------------------------------------
    def json(self, message: Message) -> Annotation:
        payload = json_payload(message)
        jm = self.json_map
        if isinstance(payload, list):
            payload = {"objects": payload}
        if not isinstance(payload, Mapping):
            what = "not JSON" if isinstance(payload, str) else f"a {type(payload).__name__}"
            return Annotation(None, message.log_time_ns, (), error=f"payload is {what}")
        raw_objects = field_of(payload, *jm.keys("objects"))
        if raw_objects is None:
            return Annotation(
                None,
                message.log_time_ns,
                (),
                error=f"no objects list (keys {', '.join(jm.keys('objects'))}; "
                "map one with [describe.annotations.json] objects = PATH)",
            )
        if not isinstance(raw_objects, list):
            return Annotation(None, message.log_time_ns, (), error="objects is not a list")
        fmt = jm.box_format or clean_text(field_of(payload, "box_format", default=""))
        objects = []
        unnamed: list[str] = []
        skipped = 0
        for obj in raw_objects:
            if isinstance(obj, str):
                obj = {"label": obj}
            if not isinstance(obj, Mapping):
                skipped += 1
                continue
            label = self.label(field_of(obj, *jm.keys("label"), default=""), unnamed)
            if not label:
                skipped += 1
                continue
            objects.append(self._json_object(obj, label, fmt))
        context = {
            k: clean_text(payload[k]) for k in ("block_color", "bowl_color") if payload.get(k)
        }
        stamp = stamp_to_ns(field_of(payload, *jm.keys("stamp")))
        camera = field_of(payload, *jm.keys("camera"))
        frame_id = field_of(payload, "header.frame_id", "frame_id")
        return Annotation(
            stamp,
            message.log_time_ns,
            tuple(objects),
            context,
            clean_text(camera) or None if isinstance(camera, str) else None,
            clean_text(frame_id) or None if isinstance(frame_id, str) else None,
            tuple(dict.fromkeys(unnamed)),
            skipped,
        )

    def _json_object(self, obj: Mapping[str, Any], label: str, fmt: str) -> SceneObject:
        jm = self.json_map
        attrs: dict[str, str] = {}
        pred_value = _first_present(obj, jm.keys("predicate"))
        if pred_value is _MISSING:
            pred_value = _first_present(obj, JSON_KEYS["predicate_fallback"])
        predicate = _text_of(pred_value)
        extra = obj.get("attributes")
        if isinstance(extra, Mapping):
            attrs.update({str(k): clean_text(v) for k, v in extra.items()})
        if obj.get("description"):
            attrs["description"] = clean_text(obj["description"])
        if "distractor" in obj:
            attrs["distractor"] = "true" if obj.get("distractor") else "false"
        box_fmt = jm.box_format or clean_text(obj.get("box_format", "")) or fmt
        box = to_box(field_of(obj, *jm.keys("box")), box_fmt)
        score = to_float(field_of(obj, *jm.keys("score")))
        track = field_of(obj, *jm.keys("track_id"))
        track_id = clean_text(track) if track is not None and not isinstance(track, bool) else ""
        return SceneObject(label, predicate, box, score, attrs, track_id or None)


def _first_present(obj: Mapping[str, Any], keys: tuple[str, ...]) -> Any:
    """The value of the first key present (even if empty), else ``_MISSING``."""
    for key in keys:
        value = field_of({"_": obj}, f"_.{key}", default=_MISSING)
        if value is not _MISSING:
            return value
        if key in obj:  # present but null
            return ""
    return _MISSING


def _text_of(value: Any) -> str:
    """A predicate from a string, or a list of strings (joined), else nothing."""
    if value is _MISSING or value is None or isinstance(value, Mapping):
        return ""
    if isinstance(value, list):
        return clean_text(", ".join(clean_text(v) for v in value if isinstance(v, str)))
    return clean_text(value)


__all__ = [
    "BOX_FORMATS",
    "JSON_KEYS",
    "Annotation",
    "JsonMap",
    "Semantics",
    "load_labels",
    "split_annotation_text",
]
