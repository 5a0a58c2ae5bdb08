"""Association for the ``relations`` stage: tracks where the stack logs no track ids.

Detections of consecutive described frames of one camera are associated by class and box
overlap: the cost of a pair is ``1 - IoU`` plus the distance between the boxes' centres in
box heights, a pair of different classes or further apart than ``max_jump`` box heights
(or whose sizes differ by more than ``max_scale``) is never matched, and the Hungarian
assignment (:func:`scipy.optimize.linear_sum_assignment`) picks the cheapest set.

A track is looked for where it would be by now, not where it was last seen (a SORT-like
motion model, without the Kalman filter):

* where its velocity in the image, from its last two frames, carries it
  (:func:`predicted`): two people crossing each other's path keep their own tracks, which
  the nearest box swaps where they meet;
* where the ego motion carries a thing standing still on the ground
  (:func:`static_predicted`; ``kappa`` per second of the last judged frame pair, from
  :func:`logscan.describe.tracking.motions`): a row of cones the car drives past at 2 Hz is
  not one cone stepping back to the next one's place each frame.

The cheaper of the two decides. A matched detection keeps its track's id; an unmatched
one starts a new track, named by the frame it was first seen in and its place there
(``~<ms>.<k>``: the log time in milliseconds and the object's index), so the same frames
give the same ids wherever a pass starts. The object says so
(``attributes["track_source"] = "associated"``); a logged id is never replaced.
``bench/tracking.py`` scores the association against logged ids.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from logscan.describe.tracking import Camera, TrackState, box_height
from logscan.records import Box, SceneObject

#: The id prefix of associated tracks (never a logged id's: those are kept as they are).
ASSOCIATED = "~"
_NO_MATCH = 1e6
#: A jump is measured in box heights, but never in fewer pixels than this (a far object's
#: few-pixel box jitters by about its own height).
MIN_GATE_PX = 10.0


def predicted(box: Box, v: tuple[float, float, float], dt_s: float) -> Box:
    """Where a box moving at image velocity ``v`` (see :attr:`TrackState.velocity`) is
    ``dt_s`` seconds on: its centre shifted, its size scaled."""
    cx = (box[0] + box[2]) / 2.0 + v[0] * dt_s
    cy = (box[1] + box[3]) / 2.0 + v[1] * dt_s
    k = math.exp(max(-1.0, min(1.0, v[2] * dt_s)))
    hw, hh = (box[2] - box[0]) / 2.0 * k, (box[3] - box[1]) / 2.0 * k
    return (cx - hw, cy - hh, cx + hw, cy + hh)


def static_predicted(box: Box, kappa: float, cam: Camera) -> Box | None:
    """Where the ego motion (``kappa`` over the time ahead) carries a box standing still on
    the ground: scaled about the focus of expansion by ``1 / (1 - kappa * depth)`` (its
    ground contact ``depth`` rows below the horizon); None above the horizon or where the
    thing would pass the camera."""
    depth = box[3] - cam.horizon
    if depth <= 2.0 or not 0.0 <= kappa * depth < 0.8:
        return None
    s = 1.0 / (1.0 - kappa * depth)
    fx, fy = cam.foe
    return (
        fx + s * (box[0] - fx),
        fy + s * (box[1] - fy),
        fx + s * (box[2] - fx),
        fy + s * (box[3] - fy),
    )


def _iou(a: Box, b: Box) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def association_cost(a: Box, b: Box, max_jump: float, max_scale: float) -> float:
    """The cost of continuing box ``a`` as box ``b`` (``_NO_MATCH`` where never matched)."""
    h = max(box_height(a), box_height(b), MIN_GATE_PX)
    scale = box_height(b) / box_height(a)
    if not 1.0 / max_scale <= scale <= max_scale:
        return _NO_MATCH
    jump = math.hypot((a[0] + a[2] - b[0] - b[2]) / 2.0, (a[1] + a[3] - b[1] - b[3]) / 2.0) / h
    if jump > max_jump:
        return _NO_MATCH
    return 1.0 - _iou(a, b) + jump


def associate(
    previous: Mapping[str, tuple[str, Box]],
    current: Sequence[tuple[str, Box]],
    *,
    max_jump: float = 1.5,
    max_scale: float = 2.5,
    alternatives: Mapping[str, Sequence[Box]] | None = None,
) -> list[str | None]:
    """For each current ``(label, box)``: the id of the previous track it continues, or None.

    Only tracks of the same label are candidates; the assignment minimises the total cost
    (:func:`association_cost`, to the track's box or the nearest of its ``alternatives``:
    other places it may be by now) and never pairs what the gate rules out."""
    import numpy as np  # here, not at import: a rescan that reuses every log loads neither
    from scipy.optimize import linear_sum_assignment

    ids = list(previous)
    out: list[str | None] = [None] * len(current)
    if not ids or not current:
        return out
    cost = np.full((len(current), len(ids)), _NO_MATCH)
    for i, (label, box) in enumerate(current):
        for j, tid in enumerate(ids):
            plabel, pbox = previous[tid]
            if plabel == label:
                places = (pbox, *(alternatives.get(tid, ()) if alternatives else ()))
                cost[i, j] = min(association_cost(p, box, max_jump, max_scale) for p in places)
    rows, cols = linear_sum_assignment(cost)
    for i, j in zip(rows, cols, strict=True):
        if cost[i, j] < _NO_MATCH:
            out[i] = ids[j]
    return out


def _places(
    state: TrackState | None, t_ns: int
) -> tuple[dict[str, tuple[str, Box]], dict[str, list[Box]]]:
    """The associated tracks' predicted boxes at ``t_ns`` (velocity first, else the ego
    motion's, else the last box), and the other predictions of each."""
    if state is None:
        return {}, {}
    dt = (t_ns - state.t_ns) / 1e9
    first: dict[str, tuple[str, Box]] = {}
    others: dict[str, list[Box]] = {}
    for k, (label, box) in state.boxes.items():
        if not k.startswith(ASSOCIATED):
            continue
        places: list[Box] = []
        if k in state.velocity:
            places.append(predicted(box, state.velocity[k], dt))
        if state.camera is not None and state.ego_rate is not None:
            still = static_predicted(box, state.ego_rate * dt, state.camera)
            if still is not None:
                places.append(still)
        places = places or [box]
        first[k] = (label, places[0])
        if len(places) > 1:
            others[k] = places[1:]
    return first, others


def with_tracks(
    objs: Sequence[SceneObject], state: TrackState | None, t_ns: int
) -> list[SceneObject]:
    """``objs`` (a frame at ``t_ns``) with an associated track id on every boxed object that
    logged none: the id of the previous frame's track it continues (``state``), else a new
    one. Objects with a logged id keep it.

    A track is looked for where it would be by now, not where it was: where its velocity
    carries it (:func:`predicted`; two people crossing each other's path keep their own
    tracks, which the nearest box swaps where they meet), and where the ego motion carries
    a thing standing still (:func:`static_predicted`; a row of cones the car drives past
    is not one cone stepping back to the next one's place each frame)."""
    if not any(o.box is not None and not o.track_id for o in objs):
        return list(objs)
    free, others = _places(state, t_ns)
    todo = [i for i, o in enumerate(objs) if o.box is not None and not o.track_id]
    current = [(objs[i].label, objs[i].box) for i in todo]
    matched = associate(free, current, alternatives=others)  # type: ignore[arg-type]
    out = list(objs)
    for i, tid in zip(todo, matched, strict=True):
        attrs = {**out[i].attributes, "track_source": "associated"}
        tid = tid or f"{ASSOCIATED}{t_ns // 1_000_000}.{i}"
        out[i] = SceneObject(out[i].label, out[i].predicate, out[i].box, out[i].score, attrs, tid)
    return out


__all__ = [
    "ASSOCIATED",
    "associate",
    "association_cost",
    "predicted",
    "static_predicted",
    "with_tracks",
]
