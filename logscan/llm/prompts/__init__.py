"""Prompt templates of the LLM monitor and their rendering.

One TOML file per profile (``driving.toml``: few-shot chain of thought;
``manipulation.toml``: zero-shot per-object template) holds the system context
(what the robot can and cannot do), the user template and the answer-format
instructions. Any field can be overridden from config. Log text is untrusted:
it is flattened to one line per object, stripped of ``<``/``>`` and put between
``<scene>`` tags the system text declares to be data.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from logscan.errors import ConfigError
from logscan.records import SceneDescription, SceneObject

PROFILES = ("driving", "manipulation")
_DIR = Path(__file__).parent
_FIELDS = (
    "system",
    "user",
    "format_text",
    "format_json",
    "score_prefix",
    "anomaly_label",
    "normal_label",
)
_UNSAFE = re.compile(r"[<>\x00-\x1f\x7f{}]+")

#: The structured answer every profile asks for where the backend supports it.
VERDICT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "objects": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "object": {"type": "string"},
                    "reasoning": {"type": "string"},
                    "anomaly": {"type": "boolean"},
                },
                "required": ["object", "reasoning", "anomaly"],
                "additionalProperties": False,
            },
        },
        "overall": {"type": "string", "enum": ["normal", "anomaly"]},
    },
    "required": ["objects", "overall"],
    "additionalProperties": False,
}


#: Bounds of :func:`bounded_schema`: objects answered at most, characters of an object's
#: name, and the least and most characters of its reasoning. llama-cpp-python turns a
#: ``maxLength`` of N into N nested optional rules, and llama.cpp's grammar parser stops
#: at a nesting depth of 256 (the server then crashed, with 400): 200 is the most measured.
MAX_ANSWERED_OBJECTS = 16
MAX_NAME_CHARS = 80
REASONING_CHARS = (60, 200)


def bounded_schema(n_objects: int, max_tokens: int) -> dict[str, Any]:
    """:data:`VERDICT_SCHEMA` bounded so that a grammar-constrained answer ends in ``max_tokens``.

    For servers that compile the schema into a grammar (``json_object_schema``:
    llama.cpp): at most one object entry per scene object (at most
    :data:`MAX_ANSWERED_OBJECTS`; not at least: a grammar that forces an entry per object
    made SmolLM2's answers 2.7 times as long, and llama-cpp-python's grammar costs about
    50 ms a token on a 2-core machine, 5 times the model's own), names of at most
    :data:`MAX_NAME_CHARS` characters, and each reasoning bounded by its share of
    ``max_tokens`` (about 3 characters a token, 45 tokens per entry for the keys and the
    name), within :data:`REASONING_CHARS`. Unbounded, SmolLM2-135M's reasoning ran on to
    ``max_tokens`` on 5 of 66 answers, which then needed a label-scoring request.
    """
    n = max(1, min(int(n_objects), MAX_ANSWERED_OBJECTS))
    per_entry = max(0, (int(max_tokens) - 30) // n - 45)
    lo, hi = REASONING_CHARS
    reasoning = max(lo, min(hi, 3 * per_entry))
    schema = copy.deepcopy(VERDICT_SCHEMA)
    objects = schema["properties"]["objects"]
    objects["maxItems"] = n
    props = objects["items"]["properties"]
    props["object"]["maxLength"] = MAX_NAME_CHARS
    props["reasoning"]["maxLength"] = reasoning
    return schema


@dataclass(frozen=True, slots=True)
class PromptTemplates:
    """Everything a profile's prompt is made of; ``digest`` keys the cache."""

    profile: str
    system: str
    user: str
    format_text: str
    format_json: str
    score_prefix: str
    anomaly_label: str
    normal_label: str

    @property
    def digest(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()

    def with_overrides(self, overrides: Mapping[str, str]) -> PromptTemplates:
        """A copy with some fields replaced (unknown field names raise :class:`ConfigError`)."""
        bad = sorted(set(overrides) - set(_FIELDS))
        if bad:
            raise ConfigError(f"prompt override {bad!r}: unknown field(s); known: {list(_FIELDS)}")
        return replace(self, **{k: str(v).strip() for k, v in overrides.items()})


def load_templates(
    profile: str = "driving",
    overrides: Mapping[str, str] | None = None,
    path: Path | str | None = None,
) -> PromptTemplates:
    """The shipped templates of ``profile``, or those in TOML ``path``, with ``overrides``."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown monitor profile {profile!r}; choose one of {list(PROFILES)}")
    source = Path(path) if path is not None else _DIR / f"{profile}.toml"
    try:
        data = tomllib.loads(source.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{str(source)!r}: cannot read prompt templates: {err}") from err
    base = load_templates(profile) if path is not None else None
    values: dict[str, str] = {}
    for name in _FIELDS:
        if name in data:
            values[name] = str(data[name]).strip()
        elif base is not None:
            values[name] = getattr(base, name)
        else:
            raise ConfigError(f"{str(source)!r}: prompt templates lack field {name!r}")
    tpl = PromptTemplates(profile=profile, **values)
    return tpl.with_overrides(overrides) if overrides else tpl


def sanitize(text: str, limit: int = 160) -> str:
    """Log text as inert prompt data: one line, no tag or brace characters, bounded."""
    return " ".join(_UNSAFE.sub(" ", text).split())[:limit]


def object_line(obj: SceneObject, profile: str) -> str:
    """One ``- ...`` line of the scene block."""
    phrase = sanitize(obj.phrase)
    desc = obj.attributes.get("description", "") if profile == "manipulation" else ""
    if desc and sanitize(desc).lower() != phrase.lower():
        phrase = f"{phrase} ({sanitize(desc)})"
    return f"- {phrase}"


def render_scene(objects: Sequence[SceneObject], profile: str) -> str:
    """The scene block's content, one object per line, in the given order."""
    return "\n".join(object_line(o, profile) for o in objects)


def schema_hint(schema: Mapping[str, Any]) -> str:
    """The schema's keys in one sentence, for servers that enforce JSON but not a schema.

    Not the JSON Schema itself: small models asked with one in the prompt answer
    with a copy of the schema (SmolLM2-135M on llama.cpp's server did).
    """
    props = schema.get("properties") or {}
    keys = ", ".join(f'"{k}"' for k in props)
    parts = [f"Reply with one JSON object with exactly the keys {keys}"]
    for name, prop in props.items():
        item = prop.get("items") or {}
        if prop.get("type") == "array" and item.get("properties"):
            inner = ", ".join(f'"{k}"' for k in item["properties"])
            parts.append(f'"{name}" is a list of objects with the keys {inner}')
        elif prop.get("enum"):
            parts.append(f'"{name}" is one of ' + " or ".join(f'"{v}"' for v in prop["enum"]))
    return "; ".join(parts) + "."


def render_messages(
    templates: PromptTemplates,
    description: SceneDescription,
    *,
    order: Sequence[int] | None = None,
    structured: bool = False,
    schema: Mapping[str, Any] | None = None,
) -> list[dict[str, str]]:
    """Chat messages (system + user) for one description, objects in ``order``.

    ``structured``: ask for JSON (``format_json``) instead of the paper's text;
    ``schema``: also spell out the JSON Schema, for servers that enforce JSON
    (``json_object``) but not a schema.
    """
    objs = description.objects
    if order is not None:
        objs = tuple(objs[i] for i in order)
    ctx = description.context
    values = {
        "scene": render_scene(objs, templates.profile),
        "task": sanitize(ctx.get("task", ""), 300) or "(not logged)",
        "block_color": sanitize(ctx.get("block_color", ""), 30) or "target",
        "bowl_color": sanitize(ctx.get("bowl_color", ""), 30) or "target",
        "format": templates.format_json if structured else templates.format_text,
    }
    if structured and schema is not None:
        values["format"] += "\n" + schema_hint(schema)
    user = templates.user
    # One pass over the placeholders, so that a value can never inject another placeholder.
    user = re.sub(
        r"\{(scene|task|block_color|bowl_color|format)\}", lambda m: values[m.group(1)], user
    )
    return [{"role": "system", "content": templates.system}, {"role": "user", "content": user}]


__all__ = [
    "MAX_ANSWERED_OBJECTS",
    "PROFILES",
    "REASONING_CHARS",
    "VERDICT_SCHEMA",
    "PromptTemplates",
    "bounded_schema",
    "load_templates",
    "object_line",
    "render_messages",
    "render_scene",
    "sanitize",
    "schema_hint",
]
