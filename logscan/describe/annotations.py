"""The ``annotations`` describer: the autonomy stack's own logged perception.

Reads ``vision_msgs/Detection2DArray`` (ROS 2 and ROS 1 layouts),
``foxglove.ImageAnnotations``, JSON perception on ``std_msgs/String`` or JSON
channels, and the manipulation ``/scene/objects`` + ``/task`` topics
(:mod:`logscan.describe.semantics`). Each camera gets its own perception topic
and each frame the message that describes it (:mod:`logscan.describe.matching`).
Every description says what could be seen: ``described`` / ``empty`` (a message
matched), ``unmatched`` (the camera has perception, none within tolerance) or
``no_source`` (the log has no perception for this camera) — never a silent
empty scene.
"""

from __future__ import annotations

import bisect
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from logscan.cache import make_key
from logscan.describe.base import (
    DescribeContext,
    check_lengths,
    clean_text,
    field_of,
)
from logscan.describe.matching import (
    CameraMatch,
    camera_keys,
    camera_period,
    message_camera,
    note_topic,
    topic_camera,
    usable,
)
from logscan.describe.options import MATCH_MODES, AnnotationsOptions
from logscan.describe.semantics import Annotation, JsonMap, Semantics, load_labels
from logscan.errors import ConfigError, DescribeError
from logscan.records import Frame, LogInfo, Message, PerceptionLink, SceneDescription

if TYPE_CHECKING:
    from logscan.sections import DescribeConfig

_TASK_RE = re.compile(
    r"\b(?:put|place|move|pick)\b.*?\b(?:the\s+)?(?P<block>[a-z]+)\s+blocks?\b.*?"
    r"\b(?:in|into|on)\s+(?:a|an|the)?\s*(?P<bowl>[a-z]+)\s+bowls?\b",
    re.IGNORECASE,
)
#: A ``topic`` option with this placeholder names one perception topic per camera.
CAMERA_PLACEHOLDER = "{camera}"


def parse_task_colors(instruction: str) -> dict[str, str]:
    """Block and bowl colours from an instruction like ``put the red blocks in a gray bowl``."""
    m = _TASK_RE.search(instruction or "")
    if not m:
        return {}
    return {"block_color": m.group("block").lower(), "bowl_color": m.group("bowl").lower()}


#: Perception types that describe no 2-D camera frame (3-D scenes, pipeline metadata).
NOT_2D = ("SceneUpdate", "Detection3DArray", "VisionInfo", "MarkerArray")


def readable(msgtype: str, encoding: str = "") -> bool:
    """Whether :class:`Semantics` reads messages of this type (and channel encoding)."""
    if msgtype.endswith(NOT_2D):
        return False
    return (
        msgtype.endswith(("Detection2DArray", "ImageAnnotations", "String"))
        or "json" in msgtype.lower()
        or encoding.lower() == "json"
    )


def parse_annotation(message: Message, semantics: Semantics | None = None) -> Annotation:
    """One perception message read with the standard semantics (``error`` set if unreadable)."""
    return (semantics or Semantics()).parse(message)


def candidate_topics(info: LogInfo, topic: str | None = None) -> list[tuple[int, str]]:
    """(tier, topic) of the perception a camera may be described from, best tier first.

    ``topic`` given: just it (its ``{camera}`` form is resolved per camera later).
    Else: readable perception topics (tier 0), then their ``noisy`` variants (1),
    then scene topics (2).
    """
    names = {t.name for t in info.topics}
    if topic:
        if CAMERA_PLACEHOLDER in topic:
            return [(0, topic)]
        if topic not in names:
            raise DescribeError(f"{info.path!r}: annotation topic {topic!r} is not in the log")
        return [(0, topic)]
    perception = [t for t in info.topics_with_role("perception") if readable(t.msgtype, t.encoding)]
    out = [(0, t.name) for t in perception if "noisy" not in t.name]
    out += [(1, t.name) for t in perception if "noisy" in t.name]
    out += [(2, t.name) for t in info.topics_with_role("scene")]
    return out


class AnnotationsDescriber:
    """Describe frames from the perception the robot itself logged.

    ``topic``: the perception topic (default: chosen per camera; a
    ``/perception/{camera}/scene`` form names one per camera); ``tolerance_ms``:
    the largest offset of a match, 0 (the default) derives it per camera from the
    log (camera and perception periods, measured lag); ``task_topic``: the
    instruction topic for manipulation context (default: the ``task`` role);
    ``labels``: a label-map file for numeric class ids; ``json_map``: dotted paths
    for JSON perception fields (``{"label": "obj.type"}``); ``match``: ``auto``,
    ``stamp`` or ``log_time`` (for stacks that stamp detections with their own
    publish time instead of the image's).
    """

    name: ClassVar[str] = "annotations"
    #: Capabilities (see Describer): logged messages are cheap to read again, no pixels.
    expensive: ClassVar[bool] = False
    needs_images: ClassVar[bool] = False
    Options: ClassVar[type[AnnotationsOptions]] = AnnotationsOptions

    @classmethod
    def from_config(cls, section: DescribeConfig) -> AnnotationsDescriber:
        """The describer ``[describe.annotations]`` describes."""
        opts: AnnotationsOptions = section.plugin_options(cls.name)
        try:
            return cls(
                topic=opts.topic or None,
                tolerance_ms=opts.tolerance_ms,
                task_topic=opts.task_topic or None,
                labels=opts.labels or None,
                json_map=dict(opts.json),
                match=opts.match,
            )
        except DescribeError as err:
            raise ConfigError(f"[describe.annotations]: {err}") from err

    @property
    def fingerprint(self) -> str:
        """What the descriptions depend on: topic, matching, labels, JSON field map."""
        return make_key(*self._key)

    def __init__(
        self,
        topic: str | None = None,
        tolerance_ms: float = 0.0,
        task_topic: str | None = None,
        labels: str | Path | None = None,
        json_map: Mapping[str, Any] | None = None,
        match: str = "auto",
    ) -> None:
        if match not in MATCH_MODES:
            raise DescribeError(
                f"annotations: match must be one of {', '.join(MATCH_MODES)}, got {match!r}"
            )
        self.match = match
        if tolerance_ms is None or tolerance_ms < 0:
            raise DescribeError(f"annotations: tolerance_ms must be >= 0, got {tolerance_ms!r}")
        self.topic = topic or None  # "" (config default) means: choose per camera
        self.tolerance_ns = int(tolerance_ms * 1e6) if tolerance_ms > 0 else None
        self.task_topic = task_topic
        self.labels_path = str(labels) if labels else None
        self.semantics = Semantics(
            load_labels(labels) if labels else None, JsonMap.from_mapping(json_map)
        )
        self._key = (
            self.name,
            self.topic,
            self.tolerance_ns,
            self.labels_path,
            tuple(sorted(self.semantics.labels.items())),  # what the file said, not only where
            tuple(sorted(self.semantics.json_map.paths.items())),
            self.semantics.json_map.box_format,
            self.match,
        )

    def needed_topics(self, info: LogInfo) -> list[str]:
        """Topics to preload besides the default context topics: the configured ones."""
        if not self.topic:
            return []
        if CAMERA_PLACEHOLDER not in self.topic:
            return [self.topic]
        keys = camera_keys([t.name for t in info.topics_with_role("camera")])
        wanted = {self.topic.replace(CAMERA_PLACEHOLDER, k) for ks in keys.values() for k in ks}
        return [t.name for t in info.topics if t.name in wanted]

    # -- planning (once per log, memoised in the context) ---------------------------------
    def _cameras(self, context: DescribeContext, frames: Sequence[Frame] = ()) -> tuple[str, ...]:
        cams = [t.name for t in context.info.topics_with_role("camera")]
        for f in frames:
            if f.topic not in cams:
                cams.append(f.topic)
        return tuple(cams)

    def _association(self, context: DescribeContext, cameras: tuple[str, ...]) -> _Association:
        key = (*self._key, "association", cameras)
        hit = context.memo.get(key)
        if hit is None:
            hit = _associate(self, context, cameras)
            context.memo[key] = hit
        return hit

    def _match(
        self,
        context: DescribeContext,
        cameras: tuple[str, ...],
        camera: str,
        frames: Sequence[Frame] = (),
    ) -> CameraMatch:
        key = (*self._key, "camera", cameras, camera)
        hit = context.memo.get(key)
        if hit is not None:
            return hit
        assoc = self._association(context, cameras)
        base = assoc.matches[camera]
        cm = CameraMatch(camera, base.topic, base.association, list(base.annotations))
        cm.warnings = list(base.warnings)
        times = context.camera_times.get(camera)
        probe = list(times) if times is not None else [f.t_ns for f in frames if f.topic == camera]
        cm.prepare(
            probe,
            camera_period(context.info, camera),
            self.tolerance_ns,
            repr(context.info.path),
            self.match,
        )
        if times is not None or probe or cm.topic is None or cm.match_by == "stamp":
            context.memo[key] = cm  # a lag measured on nothing is not kept
        return cm

    def links(self, context: DescribeContext) -> tuple[PerceptionLink, ...]:
        """One link per camera of the log: its perception topic, association, matching, lag."""
        cameras = self._cameras(context)
        assoc = self._association(context, cameras)
        out = []
        for cam in cameras:
            cm = self._match(context, cameras, cam)
            out.append(
                PerceptionLink(
                    camera=cam,
                    topic=cm.topic,
                    source=self.name,
                    association=cm.association if cm.topic else "none",  # type: ignore[arg-type]
                    match_by=cm.match_by,  # type: ignore[arg-type]
                    lag_ns=cm.lag_ns,
                    tolerance_ns=cm.tolerance_ns,
                    warnings=tuple(cm.warnings),
                )
            )
        if assoc.log_warnings and out:
            # log-level notes once: on the first camera without perception, else the first
            k = next((i for i, link in enumerate(out) if link.topic is None), 0)
            first = out[k]
            out[k] = PerceptionLink(
                first.camera,
                first.topic,
                first.source,
                first.association,
                first.match_by,
                first.lag_ns,
                first.tolerance_ns,
                (*first.warnings, *assoc.log_warnings),
            )
        return tuple(out)

    # -- describing ------------------------------------------------------------------------
    def describe(self, frames: Sequence[Frame], context: DescribeContext) -> list[SceneDescription]:
        """One description per frame, with its state (described/empty/unmatched/no_source)."""
        cameras = self._cameras(context, frames)
        tasks = self._tasks(context)
        out = []
        for frame in frames:
            cm = self._match(context, cameras, frame.topic, frames)
            ctx: dict[str, str] = {}
            task = _task_at(tasks, frame.t_ns)
            if task:
                ctx["task"] = task
                ctx.update(parse_task_colors(task))
            ann = cm.match(frame.t_ns, frame.stamp_ns) if cm.topic is not None else None
            if cm.topic is None:
                state = "no_source"
            elif ann is None:
                state = "unmatched"
            else:
                ctx.update(ann.context)
                state = "described" if ann.objects else "empty"
            out.append(
                SceneDescription(
                    ann.objects if ann is not None else (),
                    self.name,
                    ctx,
                    frame.t_ns,
                    state=state,  # type: ignore[arg-type]
                    topic=cm.topic,
                )
            )
        check_lengths(self.name, frames, out)
        return out

    def _tasks(self, context: DescribeContext) -> list[tuple[int, str]]:
        names = (
            [self.task_topic]
            if self.task_topic
            else [t.name for t in context.info.topics_with_role("task")]
        )
        tasks = []
        for name in names:
            for m in context.messages.get(name, ()):
                text = field_of(m.data, "data", default=m.data)
                if isinstance(text, (bytes, bytearray)):
                    text = bytes(text).decode("utf-8", "replace")
                if isinstance(text, str) and text.strip():
                    tasks.append((m.log_time_ns, clean_text(text, 500)))
        tasks.sort(key=lambda kv: kv[0])
        return tasks


class _Association:
    """Per camera, its perception topic and messages; plus log-level warnings."""

    def __init__(self, matches: dict[str, CameraMatch], log_warnings: list[str]) -> None:
        self.matches = matches
        self.log_warnings = log_warnings


def _associate(
    describer: AnnotationsDescriber, context: DescribeContext, cameras: tuple[str, ...]
) -> _Association:
    info = context.info
    where = repr(info.path)
    keys = camera_keys(cameras)
    multi = len(cameras) > 1
    frame_ids = context.camera_frame_ids
    names = {t.name for t in info.topics}
    log_warnings: list[str] = []
    # candidates[camera] = [(tier, specificity, order, topic, association, annotations)]
    candidates: dict[str, list[tuple[int, int, int, str, str, list[Annotation]]]] = {
        c: [] for c in cameras
    }
    topic_notes: dict[str, list[str]] = {}
    unnamed: dict[str, list[str]] = {}
    for order, (tier, topic) in enumerate(candidate_topics(info, describer.topic)):
        if CAMERA_PLACEHOLDER in topic:
            for cam in cameras:
                for k in sorted(keys[cam]):
                    name = topic.replace(CAMERA_PLACEHOLDER, k)
                    if name in names:
                        anns = [
                            describer.semantics.parse(m) for m in context.messages.get(name, ())
                        ]
                        note_topic(name, anns, where, topic_notes, unnamed, context)
                        good = usable(anns)
                        candidates[cam].append((tier, 1, order, name, "pattern", good))
                        break
            continue
        anns = [describer.semantics.parse(m) for m in context.messages.get(topic, ())]
        note_topic(topic, anns, where, topic_notes, unnamed, context)
        good = usable(anns)
        tied = topic_camera(topic, cameras, keys) if multi else (cameras[0] if cameras else None)
        per_cam: dict[str, list[Annotation]] = {}
        kinds: dict[str, Counter[str]] = {}
        refs: Counter[str] = Counter()
        unresolved = 0
        for a in good:
            named, how, ref = message_camera(a, cameras, keys, frame_ids)
            if named is None:
                names_other = ref is not None and ref.startswith("/")
                if tied is not None and not names_other:
                    per_cam.setdefault(tied, []).append(a)
                    continue
                unresolved += 1
                refs[ref if ref else "(none)"] += 1
                continue
            per_cam.setdefault(named, []).append(a)
            kinds.setdefault(named, Counter())[how] += 1
        for cam in cameras:
            mine = per_cam.get(cam, [])
            if cam != tied and not mine:
                continue
            if multi and cam == tied:
                how = "pattern"
            elif kinds.get(cam):
                how = kinds[cam].most_common(1)[0][0]
            else:
                how = "single"
            candidates[cam].append((tier, 0 if how == "single" else 1, order, topic, how, mine))
        if unresolved and (multi or tied is None):
            shown = ", ".join(repr(r) for r, _ in refs.most_common(3))
            log_warnings.append(
                f"{where}: {unresolved} of {len(good)} messages of perception topic {topic!r} "
                f"cannot be tied to a camera (they name {shown}): not used; name the camera "
                "in them (camera topic, frame_id or short name) or set [describe] topic = "
                f"'/perception/{CAMERA_PLACEHOLDER}/...'"
            )
    matches: dict[str, CameraMatch] = {}
    for cam in cameras:
        cands = sorted(candidates[cam], key=lambda c: (c[0], -c[1], c[2]))
        if not cands:
            matches[cam] = CameraMatch(cam, None, "none")
            continue
        _, _, _, topic, how, anns = cands[0]
        cm = CameraMatch(cam, topic, how, anns)
        cm.warnings.extend(topic_notes.get(topic, []))
        matches[cam] = cm
    used = {m.topic for m in matches.values() if m.topic}
    ids = sorted({i for t in used for i in unnamed.get(t, [])}, key=lambda x: (len(x), x))
    if ids:
        shown = ", ".join(ids[:8]) + (", ..." if len(ids) > 8 else "")
        fix = (
            f"not named in labels file {describer.labels_path!r}"
            if describer.labels_path
            else "shown as numbers: set [describe] labels = FILE (one name per line, or "
            "'id name' pairs) or --labels FILE"
        )
        log_warnings.append(f"{where}: numeric class ids {shown} {fix}")
    return _Association(matches, log_warnings)


def _task_at(tasks: list[tuple[int, str]], t_ns: int) -> str | None:
    """The latest instruction at or before ``t_ns`` (the first one before any was sent)."""
    if not tasks:
        return None
    i = bisect.bisect_right([t for t, _ in tasks], t_ns)
    return tasks[max(i - 1, 0)][1]


__all__ = [
    "CAMERA_PLACEHOLDER",
    "Annotation",
    "AnnotationsDescriber",
    "candidate_topics",
    "parse_annotation",
    "parse_task_colors",
    "readable",
]
