"""Field spellings and value forms of logged perception: the pure helpers of ``semantics``.

The JSON key table (documented in the README), ``[describe.annotations.json]`` dotted-path
mappings, label-map files, box forms, and the foxglove text forms.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from logscan.describe.base import as_sequence, clean_text, field_of, plain
from logscan.errors import DescribeError
from logscan.records import Box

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
#: ``[describe.annotations.json]`` keys: object-level paths, payload-level paths, and the box format hint.
JSON_OBJECT_FIELDS = ("label", "predicate", "score", "box", "track_id")
JSON_PAYLOAD_FIELDS = ("objects", "stamp", "camera")
BOX_FORMATS = ("xyxy", "xywh", "cxcywh")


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
    """User-mapped JSON fields (``[describe.annotations.json]``): dotted paths, plus a box format hint."""

    paths: Mapping[str, str] = field(default_factory=dict)
    box_format: str = ""

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> JsonMap:
        data = dict(data or {})
        fmt = str(data.pop("box_format", "") or "")
        if fmt and fmt not in BOX_FORMATS:
            raise DescribeError(
                f"[describe.annotations.json] box_format must be one of {', '.join(BOX_FORMATS)}, got {fmt!r}"
            )
        known = (*JSON_OBJECT_FIELDS, *JSON_PAYLOAD_FIELDS)
        for key, value in data.items():
            if key not in known:
                raise DescribeError(
                    f"[describe.annotations.json]: unknown key {key!r} (known: box_format, "
                    f"{', '.join(sorted(known))})"
                )
            if not isinstance(value, str) or not value.strip():
                raise DescribeError(
                    f"[describe.annotations.json] {key}: a dotted path string, got {value!r}"
                )
        return cls({k: str(v).strip() for k, v in data.items()}, fmt)

    def keys(self, name: str) -> tuple[str, ...]:
        """The keys to try for ``name``: the user's path first, then the standard spellings."""
        user = self.paths.get(name)
        return (user, *JSON_KEYS[name]) if user else JSON_KEYS[name]


def to_float(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if f == f else None


def to_box(value: Any, fmt: str = "") -> Box | None:
    """``[x0,y0,x1,y1]`` (``xyxy``), ``[x,y,w,h]`` (``xywh``), ``[cx,cy,w,h]`` or a mapping."""
    if isinstance(value, Mapping):
        x0 = to_float(field_of(value, "x0", "xmin", "left"))
        y0 = to_float(field_of(value, "y0", "ymin", "top"))
        x1 = to_float(field_of(value, "x1", "xmax", "right"))
        y1 = to_float(field_of(value, "y1", "ymax", "bottom"))
        if None not in (x0, y0, x1, y1):
            return (x0, y0, x1, y1)  # type: ignore[return-value]
        x = to_float(field_of(value, "x", "cx"))
        y = to_float(field_of(value, "y", "cy"))
        w = to_float(field_of(value, "w", "width"))
        h = to_float(field_of(value, "h", "height"))
        if None in (x, y, w, h):
            return None
        assert x is not None and y is not None and w is not None and h is not None
        if field_of(value, "cx") is not None or fmt == "cxcywh":
            return (x - w / 2, y - h / 2, x + w / 2, y + h / 2)
        return (x, y, x + w, y + h)
    seq = as_sequence(value)
    if len(seq) != 4:
        return None
    vals = [to_float(v) for v in seq]
    if any(v is None for v in vals):
        return None
    a, b, c, d = (float(v) for v in vals)  # type: ignore[arg-type]
    if fmt == "xywh":
        return (a, b, a + c, b + d)
    if fmt == "cxcywh":
        return (a - c / 2, b - d / 2, a + c / 2, b + d / 2)
    return (a, b, c, d)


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
        score = to_float(parts[2]) if len(parts) > 2 else None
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


def assign_boxes(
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
    "JSON_OBJECT_FIELDS",
    "JSON_PAYLOAD_FIELDS",
    "JsonMap",
    "assign_boxes",
    "load_labels",
    "plain",
    "split_annotation_text",
    "to_box",
    "to_float",
]
