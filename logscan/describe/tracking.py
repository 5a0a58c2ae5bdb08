"""Motion for the ``relations`` stage: what moves, what stands still, and for how long.

Tracks come from the logged ids, or where a stack logs none from
:mod:`logscan.describe.association` (their state between frames, :class:`TrackState`,
is kept here: boxes, velocities, the ego motion, and what motion each track has held).

**Motion.** A forward camera moving along the road sees a static point on the ground move
away from the focus of expansion (the image centre column on the horizon row), and its
scale grow, by the same factor ``s``, with ``s - 1`` proportional to the height of its
ground contact below the horizon (``s - 1 = kappa * (y_bottom - y_horizon)``; ``kappa``
is the ego speed times the frame gap over the focal length times the camera height, the
same for every static ground object of a frame pair). The stage estimates ``kappa`` per
frame pair as the median over the ground objects, predicts where each object's ground
contact would be had it stood still, and turns the difference into a speed over the ground
in camera heights per second (``focal``, as a share of the image width, converts the scale
difference): above ``motion_speed``, and 3 deviations of the box noise and of
``kappa``'s standard error from static, an object is ``moving``, else ``static``. Objects
on another one that moves with it are ``carried`` (its motion is its carrier's); objects
above the horizon (a signal on its pole: its ground contact is not in view) are judged by
their own scale alone, with its noise; boxes touching the image border, lower than
``motion_min_px``, with their ground contact fewer than ``motion_min_px`` rows below the
horizon (a pixel is most of their distance), or without a previous box are not judged (no
``motion`` attribute: unknown, never ``static`` by default). Motion is measured over a ``motion_baseline_s`` baseline (less
box noise per metre); one the baseline calls static is ``moving`` where the latest frame
pair alone shows it stepping sideways (:func:`sideways_step`), since a baseline mostly
spent standing lags a start by up to its length. Seen from above (a table top) there is
no ego motion to compensate and no motion is derived.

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
    #: track id -> its box's velocity in the image (centre x, centre y in pixels per second,
    #: log height per second), from its last two frames: where association looks for it.
    velocity: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    #: The camera and the ego motion of the last judged frame pair (``kappa`` per second):
    #: where the ego motion carries a static thing, for association (None: unknown).
    camera: Camera | None = None
    ego_rate: float | None = None


def _velocity(b0: Box, b1: Box, dt_s: float) -> tuple[float, float, float]:
    (x0, y0), (x1, y1) = box_centre(b0), box_centre(b1)
    return (
        (x1 - x0) / dt_s,
        (y1 - y0) / dt_s,
        math.log(box_height(b1) / box_height(b0)) / dt_s,
    )


def box_centre(b: Box) -> tuple[float, float]:
    """A box's centre (x, y)."""
    return (b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0


def box_height(b: Box) -> float:
    """A box's height, never 0 (scale ratios divide by it)."""
    return max(1e-6, b[3] - b[1])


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


def _measurable(b0: Box, b1: Box, cam: Camera, rule: MotionRule) -> bool:
    """Whether a box pair can be judged at all: neither box cut by the image border, both
    at least ``rule.min_px`` high."""
    if _touches_border(b0, cam) or _touches_border(b1, cam):
        return False
    return min(box_height(b0), box_height(b1)) >= rule.min_px


def kappa_estimate(pairs: Sequence[tuple[Box, Box]], cam: Camera) -> tuple[float, float] | None:
    """The frame pair's ``kappa`` and its standard error: the median over ground objects of
    ``(s - 1) / depth`` (``s``: the box height ratio, ``depth``: ground contact rows below
    the horizon), None with fewer than two of them; the error is the median's, from the
    objects' spread (``1.253 * 1.4826 * MAD / sqrt(n)``). Far objects' few-pixel boxes and things
    that move scatter the estimates; a near object's static prediction carries the error
    times its depth."""
    ks = []
    for b0, b1 in pairs:
        depth = b1[3] - cam.horizon
        if depth <= 2.0:
            continue
        ks.append((box_height(b1) / box_height(b0) - 1.0) / depth)
    if len(ks) < 2:
        return None
    med = float(statistics.median(ks))
    mad = float(statistics.median(abs(k - med) for k in ks))
    return med, 1.253 * 1.4826 * mad / math.sqrt(len(ks))


def ground_speed(b0: Box, b1: Box, kappa: float, dt_s: float, cam: Camera) -> float:
    """An object's speed over the ground, in camera heights per second, once the ego
    motion (``kappa``) is taken out: 0 for a static object on the ground."""
    return math.hypot(*_ground_offsets(b0, b1, kappa, cam)) / dt_s


def _ground_offsets(b0: Box, b1: Box, kappa: float, cam: Camera) -> tuple[float, float, float]:
    """(across, along, contact) displacement from where a static object would be, in
    camera heights: sideways, along the road (from the scale), and of the ground contact."""
    fx = cam.foe[0]
    depth0, depth1 = b0[3] - cam.horizon, b1[3] - cam.horizon
    s = box_height(b1) / box_height(b0)
    s_static = 1.0 + kappa * depth1
    x_static = fx + s_static * (box_centre(b0)[0] - fx)
    across = (box_centre(b1)[0] - x_static) / depth1
    along = (s - s_static) * cam.focal / max(depth1, 1e-6)
    contact = (depth1 - s_static * depth0) / depth1
    return across, along, contact


def ground_significance(
    b0: Box, b1: Box, kappa: float, cam: Camera, noise_px: float, kappa_se: float = 0.0
) -> float:
    """How many noise deviations an object's displacement from the static prediction is:
    each component of :func:`_ground_offsets` divided by the deviation that box
    coordinates jittering by ``noise_px`` and ``kappa``'s standard error ``kappa_se``
    cause, combined as a root sum of squares. The scale term is the noisy one far away
    (its deviation grows with the distance), so a walk along the road is seen near the
    camera, a walk across it far out too; ``kappa``'s error weighs on the near ones."""
    depth0 = max(b0[3] - cam.horizon, 1e-6)
    depth1 = max(b1[3] - cam.horizon, 1e-6)
    across, along, contact = _ground_offsets(b0, b1, kappa, cam)
    c0 = box_centre(b0)[0] - cam.foe[0]
    s_across = math.hypot(math.sqrt(2.0) * noise_px / depth1, kappa_se * c0)
    s_along = math.hypot(2.0 * noise_px / box_height(b1) * cam.focal / depth1, kappa_se * cam.focal)
    s_contact = math.hypot(math.sqrt(2.0) * noise_px / depth1, kappa_se * depth0)
    return math.sqrt((across / s_across) ** 2 + (along / s_along) ** 2 + (contact / s_contact) ** 2)


def own_scale_speed(b0: Box, b1: Box, dt_s: float, cam: Camera) -> float:
    """For an object whose ground contact is not in view (above the horizon): its centre's
    distance from where its own scale change moves a static point, in box heights per s."""
    fx, fy = cam.foe
    s = box_height(b1) / box_height(b0)
    c0, c1 = box_centre(b0), box_centre(b1)
    px, py = fx + s * (c0[0] - fx), fy + s * (c0[1] - fy)
    return math.hypot(c1[0] - px, c1[1] - py) / box_height(b1) / dt_s


def own_scale_significance(b0: Box, b1: Box, cam: Camera, noise_px: float) -> float:
    """How many noise deviations the displacement :func:`own_scale_speed` measures is: box
    coordinates jittering by ``noise_px`` move the centre, and the scale they give moves
    the predicted point by the scale's error times its distance from the focus of
    expansion (a small signal far out to the side: several pixels)."""
    fx, fy = cam.foe
    s = box_height(b1) / box_height(b0)
    c0, c1 = box_centre(b0), box_centre(b1)
    dist = math.hypot(c1[0] - fx - s * (c0[0] - fx), c1[1] - fy - s * (c0[1] - fy))
    s_rel = math.sqrt(2.0) * noise_px * math.hypot(1.0 / box_height(b0), 1.0 / box_height(b1))
    sigma = math.hypot(math.hypot(c0[0] - fx, c0[1] - fy) * s * s_rel, math.sqrt(2.0) * noise_px)
    return dist / sigma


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


def sideways_step(
    b0: Box, b1: Box, kappa: float, dt_s: float, cam: Camera, rule: MotionRule
) -> float | None:
    """The speed (camera heights per second) of a ground object that moved sideways over
    one short frame pair, or None where it did not: its centre column's offset from where
    the ego motion (``kappa``) takes a static point is above ``rule.speed`` and ``sigmas``
    deviations of the box noise plus of the ego motion's (``kappa`` taken as uncertain
    by its own size). The sideways offset hardly depends on the ego motion near the lane
    centre, where setting off matters; the scale and the ground contact do, and a short
    pair's ego motion is the least sure."""
    fx = cam.foe[0]
    depth1 = max(b1[3] - cam.horizon, 1e-6)
    c0, c1 = box_centre(b0)[0], box_centre(b1)[0]
    x_static = fx + (1.0 + kappa * depth1) * (c0 - fx)
    sigma = math.hypot(math.sqrt(2.0) * rule.noise_px, kappa * depth1 * (c0 - fx))
    offset = abs(c1 - x_static)
    speed = offset / depth1 / dt_s
    return speed if speed > rule.speed and offset > rule.sigmas * sigma else None


def _judge(
    objs: Sequence[SceneObject],
    hosts: Sequence[int | None],
    ref: Mapping[str, Box],
    dt: float,
    cam: Camera,
    rule: MotionRule,
) -> tuple[dict[int, tuple[bool, float]], float | None]:
    """Per judged object index, (moving, speed) against the boxes ``ref`` of ``dt`` seconds
    before; and the frame pair's kappa."""
    pairs: dict[int, tuple[Box, Box]] = {}
    for i, o in enumerate(objs):
        b0 = ref.get(o.track_id or "")
        if o.box is None or b0 is None:
            continue
        if _measurable(b0, o.box, cam, rule):
            pairs[i] = (b0, o.box)
    ground = [p for i, p in pairs.items() if hosts[i] is None and p[1][3] > cam.horizon + 2.0]
    est = kappa_estimate(ground, cam)
    kappa, kappa_se = est if est is not None else (None, 0.0)
    out: dict[int, tuple[bool, float]] = {}
    for i, (b0, b1) in pairs.items():
        if b1[3] > cam.horizon + 2.0:
            if kappa is None or min(b0[3], b1[3]) - cam.horizon < rule.min_px:
                continue  # (far out on the ground: a pixel is most of its distance)
            v = ground_speed(b0, b1, kappa, dt, cam)
            z = ground_significance(b0, b1, kappa, cam, rule.noise_px, kappa_se)
            out[i] = (v > rule.speed and z > rule.sigmas, v)
        else:
            v = own_scale_speed(b0, b1, dt, cam)
            z = own_scale_significance(b0, b1, cam, rule.noise_px)
            out[i] = (v > rule.speed and z > rule.sigmas, v)
    return out, kappa


def motions(
    objs: Sequence[SceneObject],
    hosts: Sequence[int | None],
    state: TrackState | None,
    t_ns: int,
    cam: Camera | None,
    rule: MotionRule,
) -> tuple[list[dict[str, str]], float | None]:
    """Per object, the motion attributes to add (``{}`` where not judged), and the ego
    motion: the kappa of the frame pair measured on, per second of it (None: unknown).

    ``hosts[i]``: the object ``i`` is on and moves with (None for none): it is ``carried``
    where that host moves, else judged itself. ``state`` holds the recent frames' boxes
    by track id (tracks must be set: :func:`logscan.describe.association.with_tracks`).

    Motion is measured over the ``baseline_s`` baseline (less box noise per metre); an
    object that baseline calls static is ``moving`` after all where the latest frame pair
    alone shows it stepping sideways (:func:`sideways_step`): it has just set off, and
    the long baseline, most of which it stood still in, lags its first step by up to
    ``baseline_s`` (a person who stood in the lane and walks off is no longer standing
    there)."""
    out: list[dict[str, str]] = [{} for _ in objs]
    if state is None or cam is None or not state.history or t_ns <= state.history[0][0]:
        return out, None
    t_ref, ref = _reference(state, t_ns, rule.baseline_s)
    dt = (t_ns - t_ref) / 1e9
    verdicts, kappa = _judge(objs, hosts, ref, dt, cam, rule)
    t_last, last = state.history[-1]
    if t_last > t_ref and kappa is not None:
        # the ego motion over the latest pair: the baseline's share of it (a few boxes'
        # scale over half a second says little); uncertain while the ego car brakes
        dt_last = (t_ns - t_last) / 1e9
        k_last = kappa * dt_last / dt
        for i, (moving, _v) in verdicts.items():
            o, b0 = objs[i], last.get(objs[i].track_id or "")
            if moving or b0 is None or o.box is None or o.box[3] <= cam.horizon + 2.0:
                continue
            if not _measurable(b0, o.box, cam, rule):
                continue
            v_last = sideways_step(b0, o.box, k_last, dt_last, cam, rule)
            if v_last is not None:
                verdicts[i] = (True, v_last)
    for i, (moving, v) in verdicts.items():
        out[i] = {"motion": "moving" if moving else "static", "motion_speed": f"{v:.2f}"}
    for i, h in enumerate(hosts):  # riding on a moving host: its motion is the host's
        if h is not None and out[h].get("motion") == "moving":
            out[i] = {"motion": "carried"}
    for i, o in enumerate(objs):
        word = out[i].get("motion")
        if word:  # static_s / moving_s / carried_s: how long it has held
            since = state.since.get(word, {}).get(o.track_id or "", state.t_ns)
            out[i][f"{word}_s"] = f"{min((t_ns - since) / 1e9, rule.hold_s):.1f}"
    return out, None if kappa is None else kappa / dt


def advance(
    state: TrackState | None,
    objs: Sequence[SceneObject],
    attrs: Sequence[Mapping[str, Any]],
    t_ns: int,
    keep_ns: int,
    *,
    camera: Camera | None = None,
    ego_rate: float | None = None,
) -> TrackState:
    """The camera's track state after a frame: its boxes and velocities, since when each
    has held its motion, the frames of the last ``keep_ns``, and the ``camera`` and its
    ego motion (``ego_rate``, from :func:`motions`; where None, the previous frame's)."""
    start = state.t_ns if state is not None else t_ns
    if ego_rate is None and state is not None and camera == state.camera:
        ego_rate = state.ego_rate
    nxt = TrackState(t_ns, camera=camera, ego_rate=ego_rate)
    dt = (t_ns - state.t_ns) / 1e9 if state is not None else 0.0
    for o, a in zip(objs, attrs, strict=True):
        if not o.track_id or o.box is None:
            continue
        nxt.boxes[o.track_id] = (o.label, o.box)
        before_box = state.boxes.get(o.track_id) if state is not None else None
        if before_box is not None and dt > 0:
            nxt.velocity[o.track_id] = _velocity(before_box[1], o.box, dt)
        word = a.get("motion")
        if word:
            before = state.since.get(word, {}) if state is not None else {}
            nxt.since.setdefault(word, {})[o.track_id] = before.get(o.track_id, start)
    history = state.history if state is not None else []
    now = {k: b for k, (_label, b) in nxt.boxes.items()}
    nxt.history = [h for h in history if t_ns - h[0] <= keep_ns] + [(t_ns, now)]
    return nxt


__all__ = [
    "Camera",
    "MotionRule",
    "TrackState",
    "advance",
    "box_centre",
    "box_height",
    "ground_significance",
    "ground_speed",
    "kappa_estimate",
    "motions",
    "own_scale_significance",
    "own_scale_speed",
    "sideways_step",
]
