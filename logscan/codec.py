"""The one JSON codec of a :class:`SceneDescription`, state and track ids included.

Entries written before description states existed have no ``state``: they read
back as ``described``, which is what their describer (a pixel model) produced.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from logscan.records import SceneDescription, SceneObject


def description_to_json(desc: SceneDescription) -> dict[str, Any]:
    return {
        "source": desc.source,
        "t_ns": desc.t_ns,
        "state": desc.state,
        "topic": desc.topic,
        "context": dict(desc.context),
        "objects": [
            {
                "label": o.label,
                "predicate": o.predicate,
                "box": list(o.box) if o.box is not None else None,
                "score": o.score,
                "attributes": dict(o.attributes),
                "track_id": o.track_id,
            }
            for o in desc.objects
        ],
    }


def description_from_json(data: Mapping[str, Any]) -> SceneDescription:
    return SceneDescription(
        objects=tuple(
            SceneObject(
                label=o["label"],
                predicate=o.get("predicate", ""),
                box=tuple(o["box"]) if o.get("box") is not None else None,
                score=o.get("score"),
                attributes=dict(o.get("attributes") or {}),
                track_id=o.get("track_id"),
            )
            for o in data.get("objects", [])
        ),
        source=data.get("source", ""),
        context=dict(data.get("context") or {}),
        t_ns=data.get("t_ns"),
        state=data.get("state", "described"),
        topic=data.get("topic"),
    )


__all__ = ["description_from_json", "description_to_json"]
