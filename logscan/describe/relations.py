"""The ``relations`` describer stage: what boxes and track ids say that labels do not.

Wraps any describer (``[describe.relations] source = "annotations"``, or
``owlvit`` / ``vlm``) and adds to each described object the relations its
geometry and motion show, so a stack that logs labels only ("truck", "traffic
light") still yields "traffic light on the truck, moving with it":

* **containment** -- an object whose box lies (``contain`` share of its area)
  inside a clearly larger box and does not reach that box's bottom edge (it is
  not standing on the ground in front of it) is ``on the <other>``; one that
  does reach it is ``in front of the <other>`` (forward cameras only: on a table
  top seen from above, contained is always ``on``);
* **motion** -- with track ids, an object ``on`` another whose box moved by the
  same amount as the other's since the previous described frame (within
  ``motion_tol`` of the carrier's width), while the carrier moved at all, is
  ``moving with it``; a previous frame more than ``motion_gap_s`` earlier is not
  compared with (motion across a gap in the perception says nothing); how long a
  motion has been held (``static_s``...) counts up to ``hold_s``, so a description
  depends on at most ``motion_gap_s + hold_s`` of the log before it (``history_ns``:
  a Ray window task describes that span first, and windows equal one pass);
* **position relative to the ego lane** (frames without task context: a forward
  camera) -- an object whose bottom edge lies above the ``horizon`` line is
  ``above the road``; one on the ground is ``in the ego lane`` when its bottom
  edge overlaps the lane wedge (``lane_width`` of the image width at the bottom
  row, narrowing to the vanishing point), ``in the left lane`` / ``in the right
  lane`` when it overlaps the lane beside it (one more lane width out), else
  ``left of the road`` / ``right of the road``.

The relations go into the object's predicate (after a logged predicate, joined
by ", ") and into ``attributes["relations"]``. On forward cameras every boxed
object also gets ``attributes["lane"]``: where it stands relative to the ego lane
(``ego lane``, ``left lane``, ``right lane``, ``left of the road``, ``right of the
road``, ``above the road``),
for an object ``on`` another the place of the one carrying it (a sign on a truck in
the ego lane is in the ego lane). Detectors read that attribute instead of parsing
words (the embedding detector weighs novelty by it). Labels, boxes, scores and the
description's state are untouched. A frame without boxes gains nothing, and an
unobserved frame stays unobserved. Motion needs the previous frame of the same
camera: the stage remembers, per camera, the boxes of the last frame it saw in
the log's context, so frames must come in time order (as a scan samples them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar

from logscan.cache import make_key
from logscan.describe.association import with_tracks
from logscan.describe.tracking import (
    Camera,
    MotionRule,
    TrackState,
    advance,
    box_centre,
    motions,
)
from logscan.errors import ConfigError, DescribeError
from logscan.records import Box, Frame, LogInfo, PerceptionLink, SceneDescription, SceneObject

if TYPE_CHECKING:
    from logscan.describe.base import DescribeContext, Describer
    from logscan.sections import DescribeConfig

#: Bump when the relation rules or their wording change (part of the fingerprint).
RELATIONS_VERSION = 12
#: Context keys that mark a manipulation (table-top) scene: no ego lane there.
TASK_KEYS = ("task", "block_color", "bowl_color")


@dataclass(frozen=True)
class RelationsOptions:
    """``[describe.relations]``: the wrapped describer and the geometry of the rules."""

    required: ClassVar[tuple[str, ...]] = ()

    #: The describer whose descriptions gain relations (its own table applies to it).
    source: str = "annotations"
    #: Share of an object's box area inside the other's for containment.
    contain: float = 0.8
    #: The other box must be at least this many times larger in area.
    larger: float = 2.0
    #: Largest difference of two tracks' displacements, in carrier widths, for "moving with".
    motion_tol: float = 0.15
    #: The previous described frame counts for motion only this many seconds back.
    motion_gap_s: float = 2.0
    #: How long a motion has been held (``static_s``, ``moving_s``, ``carried_s``) counts up
    #: to this many seconds: at least the ``state`` detector's ``persist_s``.
    hold_s: float = 10.0
    #: The horizon line, as a fraction of the image height from the top.
    horizon: float = 0.4
    #: The ego lane's width at the bottom row, as a fraction of the image width.
    lane_width: float = 0.35
    #: Add lane relations ("auto": only to frames without task context).
    lane: str = "auto"
    #: Associate detections without a logged track id across frames (``association``).
    associate: bool = True
    #: Above this speed over the ground, in camera heights per second, an object is moving.
    motion_speed: float = 0.4
    #: Boxes lower than this many pixels (now or in the previous frame) are not judged, nor
    #: things on the ground whose contact is fewer rows than this below the horizon.
    motion_min_px: float = 8.0
    #: Motion is measured against the described frame this many seconds back (or the
    #: oldest within ``motion_gap_s``): a longer baseline, less box noise per metre.
    motion_baseline_s: float = 1.5
    #: How many pixels a box coordinate jitters; a speed counts as motion only 3 of these
    #: deviations above 0 (far objects' scale, hence speed, is noisy).
    box_noise_px: float = 1.0
    #: The camera's focal length as a share of the image width (converts scale to speed).
    focal: float = 0.8
    #: Also write the motion into the phrase ("moving", "standing still for 6 s"), so the
    #: LLM and the text detectors read it (off: only ``attributes["motion"]``).
    motion_words: bool = False

    def __post_init__(self) -> None:
        for key, lo, hi in (
            ("contain", 0.0, 1.0),
            ("horizon", 0.0, 1.0),
            ("lane_width", 0.0, 1.0),
            ("motion_tol", 0.0, 10.0),
            ("motion_gap_s", 0.0, 3600.0),
            ("hold_s", 0.0, 3600.0),
            ("motion_speed", 0.0, 100.0),
            ("motion_min_px", 0.0, 10000.0),
            ("motion_baseline_s", 0.0, 3600.0),
            ("box_noise_px", 0.0, 1000.0),
            ("focal", 0.0, 10.0),
        ):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v <= hi:
                raise ConfigError(f"{key} must be a number in ({lo}, {hi}], got {v!r}")
        if (
            isinstance(self.larger, bool)
            or not isinstance(self.larger, (int, float))
            or self.larger < 1
        ):
            raise ConfigError(f"larger must be a number >= 1, got {self.larger!r}")
        if self.lane not in ("auto", "always", "never"):
            raise ConfigError(f"lane must be auto, always or never, got {self.lane!r}")
        for key in ("associate", "motion_words"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"{key} must be true or false, got {getattr(self, key)!r}")
        if self.source == "relations":
            raise ConfigError("source cannot be 'relations' itself")


def _area(b: Box) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def _inside_share(a: Box, b: Box) -> float:
    """Share of ``a``'s area that lies inside ``b``."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    area = _area(a)
    return ix * iy / area if area > 0 else 0.0


def _the(label: str) -> str:
    return f"the {label}"


def relate_frame(
    desc: SceneDescription,
    size: tuple[int, int] | None,
    previous: Mapping[str, Box],
    opts: RelationsOptions,
) -> SceneDescription:
    """``desc`` with each object's geometric relations added (see the module docstring).

    ``size`` is the image (width, height), ``None`` when unknown (no lane relations);
    ``previous`` maps track ids to their boxes in the camera's previous described frame.
    """
    objs = desc.objects
    if not objs or not any(o.box is not None for o in objs):
        return desc
    lane = opts.lane == "always" or (
        opts.lane == "auto" and not any(desc.context.get(k) for k in TASK_KEYS)
    )
    hosts = [_host(i, objs, opts) if o.box is not None else None for i, o in enumerate(objs)]
    own_lane = [
        _lane_relation(o.box, size, opts) if lane and size is not None and o.box else None
        for o in objs
    ]
    out: list[SceneObject] = []
    for i, o in enumerate(objs):
        rel: list[str] = []
        place = own_lane[i]
        if o.box is not None:
            host = hosts[i]
            if host is not None:
                h = objs[host]
                assert h.box is not None
                # a forward camera: reaching the other's bottom edge means standing on the
                # ground in front of it; seen from above (a table top) it is always "on"
                reaches_bottom = o.box[3] >= h.box[3] - 0.1 * (h.box[3] - h.box[1])
                if reaches_bottom and lane:
                    rel.append(f"in front of {_the(h.label)}")
                else:
                    rel.append(f"on {_the(h.label)}")
                    if _moves_with(o, h, previous, opts):
                        rel.append("moving with it")
                    place = _carrier_place(host, hosts, own_lane)
            if place is not None and not (host is not None and rel[0].startswith("on ")):
                rel.append(place)
        if not rel:
            out.append(o)
            continue
        text = ", ".join(rel)
        predicate = f"{o.predicate}, {text}" if o.predicate else text
        attrs = {**o.attributes, "relations": text}
        if place is not None:
            attrs["lane"] = place.removeprefix("in the ")
        out.append(replace(o, predicate=predicate, attributes=attrs))
    return replace(desc, objects=tuple(out))


def _carrier_place(
    host: int, hosts: Sequence[int | None], own_lane: Sequence[str | None]
) -> str | None:
    """The place of what carries an object: its host's own place, or, where the host is
    itself ``on`` something, that one's (followed up the chain, cycles cut)."""
    seen = {host}
    while (up := hosts[host]) is not None and up not in seen:
        seen.add(up)
        host = up
    return own_lane[host]


def _host(i: int, objs: Sequence[SceneObject], opts: RelationsOptions) -> int | None:
    """The smallest clearly larger box that contains object ``i``'s box, if any."""
    a = objs[i].box
    assert a is not None
    best: int | None = None
    for j, other in enumerate(objs):
        b = other.box
        if j == i or b is None or _area(b) < opts.larger * _area(a):
            continue
        if _inside_share(a, b) >= opts.contain and (
            best is None or _area(b) < _area(objs[best].box)  # type: ignore[arg-type]
        ):
            best = j
    return best


def _moves_with(
    o: SceneObject, host: SceneObject, previous: Mapping[str, Box], opts: RelationsOptions
) -> bool:
    if not o.track_id or not host.track_id or o.box is None or host.box is None:
        return False
    a0, h0 = previous.get(o.track_id), previous.get(host.track_id)
    if a0 is None or h0 is None:
        return False
    (ax, ay), (ax0, ay0) = box_centre(o.box), box_centre(a0)
    (hx, hy), (hx0, hy0) = box_centre(host.box), box_centre(h0)
    width = max(1.0, host.box[2] - host.box[0])
    da = (ax - ax0, ay - ay0)
    dh = (hx - hx0, hy - hy0)
    diff = ((da[0] - dh[0]) ** 2 + (da[1] - dh[1]) ** 2) ** 0.5
    return diff <= opts.motion_tol * width


def _lane_relation(b: Box, size: tuple[int, int], opts: RelationsOptions) -> str:
    w, h = size
    horizon = opts.horizon * h
    bottom = b[3]
    if bottom <= horizon:
        return "above the road"
    cx = (b[0] + b[2]) / 2.0
    depth = (bottom - horizon) / max(1.0, h - horizon)  # 0 at the horizon, 1 at the bottom row
    half = opts.lane_width * w / 2.0 * max(depth, 0.05)
    # the box's bottom edge overlaps the wedge: a car half in the lane is in it, and far
    # away, where the wedge is a few pixels wide, the box's own width decides
    gap = abs(cx - w / 2.0) - (b[2] - b[0]) / 2.0  # from the centre line to the nearer edge
    if gap <= half:
        return "in the ego lane"
    side = "left" if cx < w / 2.0 else "right"
    # one lane width (2 * half) beyond the ego lane's edge: the lane beside it, on the road
    if gap <= 3.0 * half:
        return f"in the {side} lane"
    return f"{side} of the road"


def _size_of(frame: Frame, desc: SceneDescription) -> tuple[int, int] | None:
    img = getattr(frame, "image", None)
    if img is not None and getattr(img, "ndim", 0) == 3 and img.shape[0] > 0 and img.shape[1] > 0:
        return int(img.shape[1]), int(img.shape[0])
    return None


def _motion_words(motion: Mapping[str, str]) -> str:
    state = motion.get("motion", "")
    if state == "static":
        return f"standing still for {motion.get('static_s', '0')} s"
    return "" if state == "carried" else state  # carried: "moving with it" says it


def _with_motion(obj: SceneObject, motion: Mapping[str, str], words: bool) -> SceneObject:
    """``obj`` with its motion attributes, and with ``words`` its motion in the phrase."""
    attrs = {**obj.attributes, **motion}
    text = _motion_words(motion) if words else ""
    if not text:
        return replace(obj, attributes=attrs)
    rel = f"{attrs['relations']}, {text}" if attrs.get("relations") else text
    attrs["relations"] = rel
    predicate = f"{obj.predicate}, {text}" if obj.predicate else text
    return replace(obj, predicate=predicate, attributes=attrs)


class RelationsDescriber:
    """Any describer's descriptions plus the relations boxes and track ids show."""

    name: ClassVar[str] = "relations"
    #: Capabilities of the default source (``annotations``); an instance takes its own
    #: source's (an ``owlvit`` source is expensive and needs pixels), set in ``__init__``.
    expensive: ClassVar[bool] = False
    needs_images: ClassVar[bool] = False
    Options: ClassVar[type[RelationsOptions]] = RelationsOptions

    def __init__(self, source: Describer, options: RelationsOptions | None = None) -> None:
        if getattr(source, "name", None) == self.name:
            raise DescribeError("relations: the wrapped describer cannot be 'relations' itself")
        self.source = source
        self.options = options or RelationsOptions(source=source.name)
        # the wrapper is as costly as what it wraps (the scan reads these per instance)
        vars(self)["expensive"] = bool(source.expensive)
        vars(self)["needs_images"] = bool(source.needs_images)

    @classmethod
    def from_config(cls, section: DescribeConfig) -> RelationsDescriber:
        from logscan.describe.registry import DESCRIBERS

        opts: RelationsOptions = section.plugin_options(cls.name)
        if opts.source not in DESCRIBERS or opts.source == cls.name:
            raise ConfigError(
                f"[describe.relations]: source {opts.source!r} is not a describer "
                f"(known: {', '.join(n for n in DESCRIBERS if n != cls.name)})"
            )
        inner = DESCRIBERS[opts.source].from_config(replace(section, describer=opts.source))
        return cls(inner, opts)

    @property
    def fingerprint(self) -> str:
        o = self.options
        return make_key(
            self.name,
            RELATIONS_VERSION,
            self.source.fingerprint,
            o.contain,
            o.larger,
            o.motion_tol,
            o.horizon,
            o.lane_width,
            o.lane,
            o.motion_gap_s,
            o.associate,
            o.motion_speed,
            o.motion_min_px,
            o.focal,
            o.motion_words,
            o.motion_baseline_s,
            o.box_noise_px,
            o.hold_s,
        )

    @property
    def history_ns(self) -> int:
        """How far back in the log a frame's description looks: the motion rule's gap, and
        the seconds a held motion counts."""
        return round((self.options.motion_gap_s + self.options.hold_s) * 1e9)

    @property
    def _gap_ns(self) -> int:
        return round(self.options.motion_gap_s * 1e9)

    def describe(self, frames: Sequence[Frame], context: DescribeContext) -> list[SceneDescription]:
        return self.relate(frames, self.source.describe(frames, context), context)

    def relate(
        self,
        frames: Sequence[Frame],
        descs: Sequence[SceneDescription],
        context: DescribeContext,
    ) -> list[SceneDescription]:
        """The source's descriptions of ``frames`` (in time order) with their relations; the
        scan calls this on every batch, also where the source's output came from the cache."""
        memo: dict[Any, Any] = context.memo
        out = []
        for f, d in zip(frames, descs, strict=True):
            key = (self.name, "tracks", f.topic)
            state: TrackState | None = memo.get(key)
            if state is not None and not 0 <= f.t_ns - state.t_ns <= self._gap_ns:
                state = None  # another pass, or a gap in the perception: nothing to continue
            if d.observed and d.objects:
                d, state = self._relate_one(f, d, state)
                memo[key] = state
            out.append(d)
        return out

    def _relate_one(
        self, f: Frame, d: SceneDescription, state: TrackState | None
    ) -> tuple[SceneDescription, TrackState]:
        """One frame's relations and motion; the camera's track state after it."""
        o = self.options
        if o.associate:
            d = replace(d, objects=tuple(with_tracks(d.objects, state, f.t_ns)))
        previous = {k: b for k, (_label, b) in state.boxes.items()} if state else {}
        size = _size_of(f, d)
        d = relate_frame(d, size, previous, o)
        forward = o.lane == "always" or (
            o.lane == "auto" and not any(d.context.get(k) for k in TASK_KEYS)
        )
        cam = (
            Camera(size[0], size[1], o.horizon * size[1], o.focal * size[0])
            if forward and size is not None and o.lane != "never"
            else None
        )
        hosts = [
            _host(i, d.objects, o)
            if "moving with it" in ob.attributes.get("relations", "")
            else None
            for i, ob in enumerate(d.objects)
        ]
        rule = MotionRule(
            o.motion_speed, o.motion_min_px, o.motion_baseline_s, o.box_noise_px, hold_s=o.hold_s
        )
        extra, ego_rate = motions(d.objects, hosts, state, f.t_ns, cam, rule)
        if any(extra):
            d = replace(
                d,
                objects=tuple(
                    _with_motion(ob, x, o.motion_words) if x else ob
                    for ob, x in zip(d.objects, extra, strict=True)
                ),
            )
        return d, advance(
            state, d.objects, extra, f.t_ns, self._gap_ns, camera=cam, ego_rate=ego_rate
        )

    def links(self, context: DescribeContext) -> tuple[PerceptionLink, ...]:
        return self.source.links(context)

    def needed_topics(self, info: LogInfo) -> list[str]:
        return self.source.needed_topics(info)


__all__ = ["RELATIONS_VERSION", "RelationsDescriber", "RelationsOptions", "relate_frame"]
