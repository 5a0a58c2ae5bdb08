"""Tracks and motion for the ``relations`` stage, also where the stack logs no track ids.

**Association.** Where perception logs no track id, detections of consecutive described
frames of one camera are associated by class and box overlap: the cost of a pair is
``1 - IoU`` plus the distance between the boxes' centres in box heights, a pair of
different classes or further apart than ``max_jump`` box heights (or whose sizes differ
by more than ``max_scale``) is never matched, and the Hungarian assignment
(:func:`scipy.optimize.linear_sum_assignment`) picks the cheapest set. A matched
detection keeps its track's id; an unmatched one starts a new track, named by the frame it
was first seen in and its place there (``~<ms>.<k>``: the log time in milliseconds and the
object's index), so the same frames give the same ids wherever a pass starts. The object
says so (``attributes["track_source"] = "associated"``); a logged id is never replaced.

**Motion.** A forward camera moving along the road sees a static point on the ground move
away from the focus of expansion (the image centre column on the horizon row), and its
scale grow, by the same factor ``s``, with ``s - 1`` proportional to the height of its
ground contact below the horizon (``s - 1 = kappa * (y_bottom - y_horizon)``; ``kappa``
is the ego speed times the frame gap over the focal length times the camera height, the
same for every static ground object of a frame pair). The stage estimates ``kappa`` per
frame pair as the median over the ground objects, predicts where each object's ground
contact would be had it stood still, and turns the difference into a speed over the ground
in camera heights per second (``focal``, as a share of the image width, converts the scale
difference): above ``motion_speed`` an object is ``moving``, else ``static``. Objects on
another one that moves with it are ``carried`` (its motion is its carrier's); objects
above the horizon (a signal on its pole: its ground contact is not in view) are judged by
their own scale alone; boxes touching the image border, smaller than ``motion_min_px``,
or without a previous box are not judged (no ``motion`` attribute: unknown, never
``static`` by default). Seen from above (a table top) there is no ego motion to
compensate and no motion is derived.

``attributes["motion"]`` holds the state, and ``attributes["<state>_s"]`` for how many
seconds of the track it has held it, up to ``hold_s`` (``static_s``: stood still,
``moving_s``, ``carried_s``): one frame pair's verdict can be box noise, a state held for
seconds is not.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from logscan.records import Box, SceneObject

#: The id prefix of associated tracks (never a logged id's: those are kept as they are).
ASSOCIATED = "~"
_NO_MATCH = 1e6
#: A jump is measured in box heights, but never in fewer pixels than this (a far object's
#: few-pixel box jitters by about its own height).
MIN_GATE_PX = 10.0


@dataclass
class TrackState:
    """What one camera's previous described frame left behind for the next."""

    t_ns: int
    #: track id -> (label, box) of the previous frame's objects.
    boxes: dict[str, tuple[str, Box]] = field(default_factory=dict)
    #: motion word -> track id -> time (ns) since which the track has held that motion.
    since: dict[str, dict[str, int]] = field(default_factory=dict)
    #: The recent described frames' boxes by track id, oldest first (motion's baselines).
    history: list[tuple[int, dict[str, Box]]] = field(default_factory=list)


def _iou(a: Box, b: Box) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _height(b: Box) -> float:
    return max(1e-6, b[3] - b[1])


def association_cost(a: Box, b: Box, max_jump: float, max_scale: float) -> float:
    """The cost of continuing box ``a`` as box ``b`` (``_NO_MATCH`` where never matched)."""
    h = max(_height(a), _height(b), MIN_GATE_PX)
    scale = _height(b) / _height(a)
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
) -> list[str | None]:
    """For each current ``(label, box)``: the id of the previous track it continues, or None.

    Only tracks of the same label are candidates; the assignment minimises the total cost
    (:func:`association_cost`) and never pairs what the gate rules out."""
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
                cost[i, j] = association_cost(pbox, box, max_jump, max_scale)
    rows, cols = linear_sum_assignment(cost)
    for i, j in zip(rows, cols, strict=True):
        if cost[i, j] < _NO_MATCH:
            out[i] = ids[j]
    return out


def with_tracks(
    objs: Sequence[SceneObject], state: TrackState | None, t_ns: int
) -> list[SceneObject]:
    """``objs`` (a frame at ``t_ns``) with an associated track id on every boxed object that
    logged none: the id of the previous frame's track it continues (``state``), else a new
    one. Objects with a logged id keep it."""
    if not any(o.box is not None and not o.track_id for o in objs):
        return list(objs)
    prev = state.boxes if state is not None else {}
    free = {k: v for k, v in prev.items() if k.startswith(ASSOCIATED)}
    todo = [i for i, o in enumerate(objs) if o.box is not None and not o.track_id]
    matched = associate(free, [(objs[i].label, objs[i].box) for i in todo])  # type: ignore[misc]
    out = list(objs)
    for i, tid in zip(todo, matched, strict=True):
        attrs = {**out[i].attributes, "track_source": "associated"}
        tid = tid or f"{ASSOCIATED}{t_ns // 1_000_000}.{i}"
        out[i] = SceneObject(out[i].label, out[i].predicate, out[i].box, out[i].score, attrs, tid)
    return out


@dataclass(frozen=True)
class Camera:
    """What motion needs of a forward camera: image size, horizon row and focal length."""

    width: float
    height: float
    horizon: float  # row, pixels from the top
    focal: float  # pixels

    @property
    def foe(self) -> tuple[float, float]:
        return self.width / 2.0, self.horizon


def _touches_border(b: Box, cam: Camera) -> bool:
    return b[0] <= 1.0 or b[1] <= 1.0 or b[2] >= cam.width - 2.0 or b[3] >= cam.height - 2.0


def estimate_kappa(pairs: Sequence[tuple[Box, Box]], cam: Camera) -> float | None:
    """The frame pair's ``kappa``: the median over ground objects of ``(s - 1) / depth``
    (``s``: the box height ratio, ``depth``: ground contact rows below the horizon); None
    with fewer than two ground objects."""
    ks = []
    for b0, b1 in pairs:
        depth = b1[3] - cam.horizon
        if depth <= 2.0:
            continue
        ks.append((_height(b1) / _height(b0) - 1.0) / depth)
    return float(statistics.median(ks)) if len(ks) >= 2 else None


def ground_speed(b0: Box, b1: Box, kappa: float, dt_s: float, cam: Camera) -> float:
    """An object's speed over the ground, in camera heights per second, once the ego
    motion (``kappa``) is taken out: 0 for a static object on the ground."""
    return math.hypot(*_ground_offsets(b0, b1, kappa, cam)) / dt_s


def _ground_offsets(b0: Box, b1: Box, kappa: float, cam: Camera) -> tuple[float, float, float]:
    """(across, along, contact) displacement from where a static object would be, in
    camera heights: sideways, along the road (from the scale), and of the ground contact."""
    fx = cam.foe[0]
    depth0, depth1 = b0[3] - cam.horizon, b1[3] - cam.horizon
    s = _height(b1) / _height(b0)
    s_static = 1.0 + kappa * depth1
    x_static = fx + s_static * ((b0[0] + b0[2]) / 2.0 - fx)
    across = ((b1[0] + b1[2]) / 2.0 - x_static) / depth1
    along = (s - s_static) * cam.focal / max(depth1, 1e-6)
    contact = (depth1 - s_static * depth0) / depth1
    return across, along, contact


def ground_significance(b0: Box, b1: Box, kappa: float, cam: Camera, noise_px: float) -> float:
    """How many noise deviations an object's displacement from the static prediction is:
    each component of :func:`_ground_offsets` divided by the deviation box coordinates
    jittering by ``noise_px`` alone cause, combined as a root sum of squares. The scale
    term is the noisy one far away (its deviation grows with the distance), so a walk
    along the road is seen near the camera, a walk across it far out too."""
    depth1 = max(b1[3] - cam.horizon, 1e-6)
    across, along, contact = _ground_offsets(b0, b1, kappa, cam)
    s_across = math.sqrt(2.0) * noise_px / depth1
    s_along = 2.0 * noise_px / _height(b1) * cam.focal / depth1
    return math.sqrt((across / s_across) ** 2 + (along / s_along) ** 2 + (contact / s_across) ** 2)


def own_scale_speed(b0: Box, b1: Box, dt_s: float, cam: Camera) -> float:
    """For an object whose ground contact is not in view (above the horizon): its centre's
    distance from where its own scale change moves a static point, in box heights per s."""
    fx, fy = cam.foe
    s = _height(b1) / _height(b0)
    c0 = ((b0[0] + b0[2]) / 2.0, (b0[1] + b0[3]) / 2.0)
    c1 = ((b1[0] + b1[2]) / 2.0, (b1[1] + b1[3]) / 2.0)
    px, py = fx + s * (c0[0] - fx), fy + s * (c0[1] - fy)
    return math.hypot(c1[0] - px, c1[1] - py) / _height(b1) / dt_s


@dataclass(frozen=True)
class MotionRule:
    """The motion thresholds (``[describe.relations]``): see the module docstring."""

    speed: float = 0.4
    min_px: float = 8.0
    baseline_s: float = 1.5
    noise_px: float = 1.0
    #: A displacement counts as motion only this many noise deviations from static.
    sigmas: float = 3.0
    #: How long a held motion counts up to (seconds): a description depends on a bounded
    #: stretch of the log before it.
    hold_s: float = 10.0


def _reference(state: TrackState, t_ns: int, baseline_s: float) -> tuple[int, dict[str, Box]]:
    """The frame motion is measured against: the latest at least ``baseline_s`` before
    ``t_ns``, else the oldest remembered (a shorter baseline, judged with its noise)."""
    old = [h for h in state.history if t_ns - h[0] >= baseline_s * 1e9]
    return old[-1] if old else state.history[0]


def motions(
    objs: Sequence[SceneObject],
    hosts: Sequence[int | None],
    state: TrackState | None,
    t_ns: int,
    cam: Camera | None,
    rule: MotionRule,
) -> tuple[list[dict[str, str]], float | None]:
    """Per object, the motion attributes to add (``{}`` where not judged), and the kappa of
    the frame pair measured on.

    ``hosts[i]``: the object ``i`` is on and moves with (None for none): it is ``carried``
    where that host moves, else judged itself. ``state`` holds the recent frames' boxes
    by track id (tracks must be set: :func:`with_tracks`)."""
    out: list[dict[str, str]] = [{} for _ in objs]
    if state is None or cam is None or not state.history or t_ns <= state.history[0][0]:
        return out, None
    t_ref, ref = _reference(state, t_ns, rule.baseline_s)
    dt = (t_ns - t_ref) / 1e9
    pairs: dict[int, tuple[Box, Box]] = {}
    for i, o in enumerate(objs):
        b0 = ref.get(o.track_id or "")
        if o.box is None or b0 is None:
            continue
        if _touches_border(o.box, cam) or _touches_border(b0, cam):
            continue
        if min(_height(o.box), _height(b0)) < rule.min_px:
            continue
        pairs[i] = (b0, o.box)
    ground = [p for i, p in pairs.items() if hosts[i] is None and p[1][3] > cam.horizon + 2.0]
    kappa = estimate_kappa(ground, cam)
    for i, (b0, b1) in pairs.items():
        if b1[3] > cam.horizon + 2.0:
            if kappa is None:
                continue
            v = ground_speed(b0, b1, kappa, dt, cam)
            z = ground_significance(b0, b1, kappa, cam, rule.noise_px)
            moving = v > rule.speed and z > rule.sigmas
        else:
            v = own_scale_speed(b0, b1, dt, cam)
            moving = v > rule.speed
        out[i] = {"motion": "moving" if moving else "static", "motion_speed": f"{v:.2f}"}
    for i, h in enumerate(hosts):  # riding on a moving host: its motion is the host's
        if h is not None and out[h].get("motion") == "moving":
            out[i] = {"motion": "carried"}
    for i, o in enumerate(objs):
        word = out[i].get("motion")
        if word:  # static_s / moving_s / carried_s: how long it has held
            since = state.since.get(word, {}).get(o.track_id or "", state.t_ns)
            out[i][f"{word}_s"] = f"{min((t_ns - since) / 1e9, rule.hold_s):.1f}"
    return out, kappa


def advance(
    state: TrackState | None,
    objs: Sequence[SceneObject],
    attrs: Sequence[Mapping[str, Any]],
    t_ns: int,
    keep_ns: int,
) -> TrackState:
    """The camera's track state after a frame: its boxes, since when each has held its
    motion, and the frames of the last ``keep_ns``."""
    start = state.t_ns if state is not None else t_ns
    nxt = TrackState(t_ns)
    for o, a in zip(objs, attrs, strict=True):
        if not o.track_id or o.box is None:
            continue
        nxt.boxes[o.track_id] = (o.label, o.box)
        word = a.get("motion")
        if word:
            before = state.since.get(word, {}) if state is not None else {}
            nxt.since.setdefault(word, {})[o.track_id] = before.get(o.track_id, start)
    history = state.history if state is not None else []
    now = {k: b for k, (_label, b) in nxt.boxes.items()}
    nxt.history = [h for h in history if t_ns - h[0] <= keep_ns] + [(t_ns, now)]
    return nxt


__all__ = [
    "ASSOCIATED",
    "Camera",
    "MotionRule",
    "TrackState",
    "advance",
    "associate",
    "association_cost",
    "estimate_kappa",
    "ground_significance",
    "ground_speed",
    "motions",
    "own_scale_speed",
    "with_tracks",
]
