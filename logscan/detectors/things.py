"""What a perceived thing is and what state it is in, as the context detectors read them.

A label names a kind of thing, and stacks often write its situation into it ("traffic
cone ahead in the lane", "person in the driving lane ahead"): :func:`head_phrase` keeps
the kind. :func:`what_text` is the thing with its logged predicate and description (the
relations stage's geometry left out); :func:`state_of` its motion state, as the
``state`` detector's table keys it (see :mod:`logscan.detectors.context`).
"""

from __future__ import annotations

from logscan.records import SceneObject


def what_text(obj: SceneObject) -> str:
    """What an object is: its label and logged predicate (without the relations the
    relations stage appended) plus its logged description."""
    pred = obj.predicate
    rel = obj.attributes.get("relations", "") if obj.attributes else ""
    if rel and pred.endswith(rel):
        pred = pred[: len(pred) - len(rel)].rstrip(", ").strip()
    base = f"{obj.label} {pred}".strip()
    desc = obj.attributes.get("description", "") if obj.attributes else ""
    return f"{base}: {desc}" if desc and desc != base else base


#: Words after which a label stops naming the thing and starts saying where or how it is.
_PLACE_WORDS = frozenset(
    (
        *("in", "on", "at", "by", "with", "near", "along", "behind", "beside", "under"),
        *("over", "above", "across", "inside", "from", "to", "into", "onto", "through"),
        *("around", "next", "outside", "against", "ahead", "nearby", "off"),
    )
)


def head_phrase(label: str) -> str:
    """What kind of thing a label names, its situation left out: the words before the first
    preposition, participle (``-ing``, ``-ed``) or punctuation after the first word.

    "person in the driving lane ahead" -> "person"; "police officer signalling stop" ->
    "police officer"; "tall street tree on the grass verge" -> "tall street tree";
    "red traffic light" stays. Stacks word their classes long or short; the state table
    asks what a thing is, so that every wording of a person meets the others.
    """
    words = label.replace(",", " , ").replace(":", " : ").split()
    out: list[str] = []
    for i, w in enumerate(words):
        lw = w.lower()
        if i > 0 and (
            lw in _PLACE_WORDS or lw in {",", ":"} or (len(lw) > 4 and lw.endswith(("ing", "ed")))
        ):
            break
        out.append(w)
    return " ".join(out) or label


IN_LANE = "in the ego lane"
#: How long (seconds) a motion must have been held before the context detectors judge it
#: (``persist_s``); the relations stage counts held seconds up to its ``hold_s``.
DEFAULT_PERSIST_S = 1.0


def state_of(obj: SceneObject, persist_s: float = 0.0) -> str | None:
    """The object's state as the relations stage gave it, as the state table keys it:
    its motion and, in the ego lane, the place ("static, in the ego lane"); off the ego
    lane its motion alone ("moving"). None where its motion is unknown or has not yet been
    held for ``persist_s`` seconds (``static_s``, ``moving_s``, ``carried_s``: one frame
    pair's verdict can be box noise).

    Where the car drives, what a thing does there is the question (people cross the lane;
    one standing in it for seconds does not); off it, whether that kind of thing moves at
    all (a cone walking along the kerb), not on which side or how far out: a car parked at
    the kerb is a car standing still, as cars do at a red light.
    """
    attrs = obj.attributes or {}
    motion = attrs.get("motion")
    if not motion:
        return None
    held = attrs.get(f"{motion}_s")
    if persist_s > 0 and held is not None:
        try:
            if float(held) < persist_s:
                return None
        except ValueError:
            return None
    lane = str(attrs.get("lane") or "")
    return f"{motion}, {IN_LANE}" if "ego lane" in lane else str(motion)


def fit_states(obj: SceneObject, persist_s: float = 0.0) -> tuple[str, ...]:
    """The state-table keys a nominal object fills: :func:`state_of`'s, and, in the ego
    lane, its motion alone too (a person crossing the lane is a person moving)."""
    st = state_of(obj, persist_s)
    if st is None:
        return ()
    motion = str(obj.attributes["motion"])
    return (st, motion) if st != motion else (st,)


__all__ = ["DEFAULT_PERSIST_S", "IN_LANE", "fit_states", "head_phrase", "state_of", "what_text"]
