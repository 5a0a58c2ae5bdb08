"""How much an object's novelty matters to the policy: where it is, and what it resembles.

The paper's definition of a semantic anomaly is an observation that may make the
policy misbehave, not merely an unfamiliar one. A strange object beside the road
("newspaper box", "row of bicycles at a rack") is new to a small nominal set but
harmless; the same strangeness in the ego lane, or on a vehicle ahead, is not. So
the embedding detector's novelty of each object is multiplied by a *relevance*
weight in [0, 1]:

* **1** for an object on the road: in the ego lane or the lane beside it
  (``attributes["lane"]`` ``ego lane``, ``left lane``, ``right lane``, which the
  ``relations`` stage writes from the boxes, for a carried object the carrier's
  place: what stands in the next lane can cross into the ego lane, as the oncoming
  lane's elephant of the samples does), and for an object whose place is not known
  (no boxes, no relations stage, a camera that is not forward): logscan never
  discounts what it cannot place;
* elsewhere (left or right of the road, above it): ``off_lane_weight``, unless the
  object looks like a class the policy reacts to (``reactive``): then the larger of
  ``off_lane_weight`` and its resemblance (the cosine similarity, clipped to [0, 1],
  of its label to the nearest reactive class name). "Looks like" means its label is
  nearer to a reactive class than to every *ordinary* class (the background
  vocabulary's classes that are not reactive): a stop sign printed on a billboard
  is nearer "stop sign" than "billboard" and keeps its weight; a "traffic barrel" or
  a "signal cabinet" shares a word with "traffic light" but is nearer "traffic
  cone" or "junction box", and does not. With ``background = "none"`` there are no
  ordinary classes to compare with, and the resemblance alone decides.

In manipulation the policy reacts to the task's targets: what resembles them in colour
(:data:`BASIC_COLOUR_TERMS` and the nominal tasks' colours are what a target's colour is
contrasted with) is what the target score measures.

The reactive classes are a documented list, configurable per detector
(``[detect.embedding] reactive = [...]``); the default is :data:`DRIVING_REACTIVE`.
``off_lane_weight = 1`` turns the weighting off. On the development corpus
``off_lane_weight`` 0.3 / 0.5 / 1.0 measured drive TNR 0.96 / 0.87 / 0.63 at TPR 1.00
(road users among the reactive classes, as a first version had them); 0.3 is the default.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from logscan.records import SceneObject

if TYPE_CHECKING:
    from logscan.detectors.text import TextEncoder

#: The attribute value of an object in the ego lane (``describe.relations``).
EGO_LANE = "ego lane"
#: The places on the road (weight 1): the ego lane and the lanes beside it.
ON_ROAD = frozenset({EGO_LANE, "left lane", "right lane"})
#: The classes a driving policy reacts to wherever they stand: traffic control (the
#: traffic-control group of the shipped background vocabulary, plus the common sign
#: kinds). Road users are not in it: where the policy must react to one, in the ego
#: lane, the weight is 1 anyway, and beside the road an unfamiliar thing named like
#: a road user (a row of parked bicycles) is ordinary. Measured on the development
#: corpus (``tools/evalgen --corpus dev``), adding car, truck, bus, motorcycle,
#: pedestrian and cyclist lowered drive TNR from 1.00 to 0.96 at the same TPR.
DRIVING_REACTIVE = (
    "traffic light",
    "traffic sign",
    "stop sign",
    "speed limit sign",
    "yield sign",
)


#: The eleven basic colour terms of English (Berlin & Kay, "Basic Color Terms", 1969),
#: in the spelling the task texts use ("gray"); ``grey`` counts as the same term.
BASIC_COLOUR_TERMS = (
    "black", "white", "red", "green", "yellow", "blue", "brown", "purple", "pink", "orange", "gray",
)  # fmt: skip
SAME_COLOUR = {"grey": "gray"}


def colour_known(obj: SceneObject) -> bool:
    """Whether the object's label or logged description names a basic colour (a target
    score has a colour to compare only then)."""
    desc = obj.attributes.get("description", "") if obj.attributes else ""
    words = re.findall(r"[a-z]+", f"{obj.label} {desc}".lower())
    return any(w in BASIC_COLOUR_TERMS or w in SAME_COLOUR for w in words)


def relevance(
    objects: Sequence[SceneObject],
    encoder: TextEncoder,
    *,
    off_lane_weight: float,
    reactive: Sequence[str],
    ordinary: Sequence[str] = (),
) -> np.ndarray:
    """The relevance weight of each object (see the module docstring); ``ordinary`` are
    the non-reactive class names a look-alike must be nearer to a reactive one than to."""
    w = np.ones(len(objects), dtype=np.float64)
    off = [i for i, o in enumerate(objects) if o.attributes.get("lane", EGO_LANE) not in ON_ROAD]
    if not off or off_lane_weight >= 1.0:
        return w
    w[off] = off_lane_weight
    if reactive:
        emb = encoder.encode([objects[i].label for i in off]).astype(np.float64)
        bank = encoder.encode(list(reactive)).astype(np.float64)
        resemblance = (emb @ bank.T).max(axis=1)
        looks_like = np.ones(len(off), dtype=bool)
        if ordinary:
            plain = encoder.encode(list(ordinary)).astype(np.float64)
            looks_like = resemblance > (emb @ plain.T).max(axis=1)
        w[off] = np.where(
            looks_like, np.maximum(off_lane_weight, np.clip(resemblance, 0.0, 1.0)), w[off]
        )
    return w


def ordinary_classes(classes: Sequence[str], reactive: Sequence[str]) -> list[str]:
    """The background ``classes`` that are not reactive (compared in lower case)."""
    react = {c.strip().lower() for c in reactive}
    return sorted({c for c in classes if c.strip().lower() not in react})


__all__ = [
    "BASIC_COLOUR_TERMS",
    "DRIVING_REACTIVE",
    "EGO_LANE",
    "ON_ROAD",
    "SAME_COLOUR",
    "colour_known",
    "ordinary_classes",
    "relevance",
]
