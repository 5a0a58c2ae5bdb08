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
  dotted paths mapped in config (``[describe.json] label = "obj.type"``).

A message that cannot be read becomes an :class:`Annotation` with ``error`` set
(counted and reported by the describer), never a silent empty scene.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from logscan.describe.base import (
    as_sequence,
    clean_text,
    field_of,
    json_payload,
    stamp_to_ns,
)
from logscan.errors import DescribeError
from logscan.records import Box, Message, SceneObject

#: JSON key spellings accepted, in lookup order (the README documents this table).
JSON_KEYS: Mapping[str, tuple[str, ...]] = {
    "objects": ("objects", "detections"),
    "label": ("label", "class", "class_name", "category", "name"),
    "predicate": ("predicate", "relation", "context"),
    "predicate_fallback": ("attributes", "description"),
    "score": ("score", "confidence"),
    "box": ("box", "bbox"),
    "box_format": ("box_format",),
    "track_id": ("track_id", "tracking_id", "id"),
    "stamp": ("stamp_ns", "frame_stamp_ns", "stamp", "header.stamp", "timestamp"),
    "camera": ("camera", "camera_topic", "frame_id", "header.frame_id"),
}
#: ``[describe.json]`` keys: object-level paths, payload-level paths, and the box format hint.
JSON_OBJECT_FIELDS = ("label", "predicate", "score", "box", "track_id")
JSON_PAYLOAD_FIELDS = ("objects", "stamp", "camera")
BOX_FORMATS = ("xyxy", "xywh", "cxcywh")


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


def load_labels(path: str | Path) -> dict[str, str]:
    """A label map file: one name per line (line k names class id k), or ``id name`` pairs.

    The pair form is used when every non-blank line starts with an integer
    followed by a name (``3 car``, ``3: car``, ``3,car``); ``#`` lines are comments
    there. Ids are returned as decimal strings.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DescribeError(f"{str(p)!r}: cannot read labels file: {err}") from err
    lines = text.splitlines()
    content = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    pair = re.compile(r"^\s*(-?\d+)\s*[:,=\s]\s*(\S.*?)\s*$")
    if content and all(pair.match(ln) for ln in content):
        out = {}
        for ln in content:
            m = pair.match(ln)
            assert m is not None
            out[str(int(m.group(1)))] = clean_text(m.group(2))
        return out
    while lines and not lines[-1].strip():
        lines.pop()
    names = {str(k): clean_text(ln) for k, ln in enumerate(lines) if ln.strip()}
    if not names:
        raise DescribeError(f"{str(p)!r}: labels file names no class")
    return names


@dataclass(frozen=True, slots=True)
class JsonMap:
    """User-mapped JSON fields (``[describe.json]``): dotted paths, plus a box format hint."""

    paths: Mapping[str, str] = field(default_factory=dict)
    box_format: str = ""

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> JsonMap:
        data = dict(data or {})
        fmt = str(data.pop("box_format", "") or "")
        if fmt and fmt not in BOX_FORMATS:
            raise DescribeError(
                f"[describe.json] box_format must be one of {', '.join(BOX_FORMATS)}, got {fmt!r}"
            )
        known = (*JSON_OBJECT_FIELDS, *JSON_PAYLOAD_FIELDS)
        for key, value in data.items():
            if key not in known:
                raise DescribeError(
                    f"[describe.json]: unknown key {key!r} (known: box_format, "
                    f"{', '.join(sorted(known))})"
                )
            if not isinstance(value, str) or not value.strip():
                raise DescribeError(f"[describe.json] {key}: a dotted path string, got {value!r}")
        return cls({k: str(v).strip() for k, v in data.items()}, fmt)

    def keys(self, name: str) -> tuple[str, ...]:
        """The keys to try for ``name``: the user's path first, then the standard spellings."""
        user = self.paths.get(name)
        return (user, *JSON_KEYS[name]) if user else JSON_KEYS[name]


def _float(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if f == f else None


def _to_box(value: Any, fmt: str = "") -> Box | None:
    """``[x0,y0,x1,y1]`` (``xyxy``), ``[x,y,w,h]`` (``xywh``), ``[cx,cy,w,h]`` or a mapping."""
    if isinstance(value, Mapping):
        x0 = _float(field_of(value, "x0", "xmin", "left"))
        y0 = _float(field_of(value, "y0", "ymin", "top"))
        x1 = _float(field_of(value, "x1", "xmax", "right"))
        y1 = _float(field_of(value, "y1", "ymax", "bottom"))
        if None not in (x0, y0, x1, y1):
            return (x0, y0, x1, y1)  # type: ignore[return-value]
        x = _float(field_of(value, "x", "cx"))
        y = _float(field_of(value, "y", "cy"))
        w = _float(field_of(value, "w", "width"))
        h = _float(field_of(value, "h", "height"))
        if None in (x, y, w, h):
            return None
        assert x is not None and y is not None and w is not None and h is not None
        if field_of(value, "cx") is not None or fmt == "cxcywh":
            return (x - w / 2, y - h / 2, x + w / 2, y + h / 2)
        return (x, y, x + w, y + h)
    seq = as_sequence(value)
    if len(seq) != 4:
        return None
    vals = [_float(v) for v in seq]
    if any(v is None for v in vals):
        return None
    a, b, c, d = (float(v) for v in vals)  # type: ignore[arg-type]
    if fmt == "xywh":
        return (a, b, a + c, b + d)
    if fmt == "cxcywh":
        return (a - c / 2, b - d / 2, a + c / 2, b + d / 2)
    return (a, b, c, d)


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
        if re.fullmatch(r"-?\d+", text):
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
                s = _float(field_of(r, "hypothesis.score", "score"))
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
            score = _float(field_of(best, "hypothesis.score", "score"))
            track = field_of(det, "tracking_id", "id", default="")
            track_id = clean_text(track) if not isinstance(track, bool) else ""
            box = None
            bbox = field_of(det, "bbox")
            if bbox is not None:
                cx = _float(field_of(bbox, "center.position.x", "center.x"))
                cy = _float(field_of(bbox, "center.position.y", "center.y"))
                sx = _float(field_of(bbox, "size_x"))
                sy = _float(field_of(bbox, "size_y"))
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
                x, y = _float(field_of(p, "x")), _float(field_of(p, "y"))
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
            pos = (_float(field_of(t, "position.x")), _float(field_of(t, "position.y")))
            parsed.append((label, predicate, score, pos))
        boxes = _assign_boxes([p[3] for p in parsed], shapes, by_index=len(texts) == len(shapes))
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
        payload = plain(json_payload(message))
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
                "map one with [describe.json] objects = PATH)",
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
        box = _to_box(field_of(obj, *jm.keys("box")), box_fmt)
        score = _float(field_of(obj, *jm.keys("score")))
        track = field_of(obj, *jm.keys("track_id"))
        track_id = clean_text(track) if track is not None and not isinstance(track, bool) else ""
        return SceneObject(label, predicate, box, score, attrs, track_id or None)


_MISSING = object()


def plain(value: Any) -> Any:
    """JSON decoded into namespaces (JSON channels) back into dicts and lists."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, SimpleNamespace):
        return {k: plain(v) for k, v in vars(value).items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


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


_SCORE_PAREN = re.compile(r"^(?P<rest>.*?)\s*\(\s*(?P<score>\d*\.?\d+)\s*(?P<pct>%?)\s*\)$")
_SCORE_TAIL = re.compile(r"^(?P<rest>.*?)\s+(?P<score>\d*\.\d+|[01]|\d{1,3}(?=%))(?P<pct>%?)$")


def split_annotation_text(text: str) -> tuple[str, str, float | None]:
    """A foxglove text as (label, predicate, score).

    Accepts ``label | predicate | score``, ``label score`` (``person 0.89``, ``person 89%``),
    ``label (score)``, ``label: predicate`` and combinations (``car: parked 0.7``). A trailing
    number counts as a score only in [0, 1] (or as a percentage).
    """
    if "|" in text:
        parts = [p.strip() for p in text.split("|")]
        score = _float(parts[2]) if len(parts) > 2 else None
        return parts[0], parts[1] if len(parts) > 1 else "", score
    score = None
    for pattern in (_SCORE_PAREN, _SCORE_TAIL):
        m = pattern.match(text)
        if m and m.group("rest"):
            value = float(m.group("score"))
            if m.group("pct"):
                value /= 100.0
            if 0.0 <= value <= 1.0:
                score, text = value, m.group("rest").strip()
                break
    label, sep, predicate = text.partition(":")
    return label.strip(), predicate.strip() if sep else "", score


def _assign_boxes(
    positions: list[tuple[float | None, float | None]], shapes: list[Box], *, by_index: bool
) -> list[Box | None]:
    """Give each text the point loop whose top-left corner is nearest (each loop used once).

    Texts without a position are paired by index when there is one loop per text.
    """
    out: list[Box | None] = [None] * len(positions)
    if not shapes:
        return out
    pairs = []
    for i, (x, y) in enumerate(positions):
        if x is None or y is None:
            continue
        for j, (x0, y0, x1, y1) in enumerate(shapes):
            # a label is drawn at its box's top-left corner (on it, just above or inside)
            d = ((x - x0) ** 2 + (y - y0) ** 2) ** 0.5
            reach = max(40.0, 0.5 * max(x1 - x0, y1 - y0))
            if d <= reach:
                pairs.append((d, i, j))
    used_t: set[int] = set()
    used_s: set[int] = set()
    for _, i, j in sorted(pairs):
        if i not in used_t and j not in used_s:
            out[i] = shapes[j]
            used_t.add(i)
            used_s.add(j)
    if by_index:
        for i, (x, y) in enumerate(positions):
            if out[i] is None and (x is None or y is None) and i not in used_s:
                out[i] = shapes[i]
    return out


__all__ = [
    "BOX_FORMATS",
    "JSON_KEYS",
    "Annotation",
    "JsonMap",
    "Semantics",
    "load_labels",
    "split_annotation_text",
]
