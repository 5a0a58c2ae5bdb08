"""Which perception describes which camera, and which message describes which frame.

Association (per camera, its own perception): a perception topic is tied to a
camera by a per-camera topic pattern (``/perception/front/scene`` for
``/camera/front/image_raw``, or a configured ``/perception/{camera}/scene``), or
message by message: the message names the camera by its exact topic, its
``frame_id`` (``camera_front_optical_frame``) or a short name that is one segment
of the camera topic (``"front"``). In a one-camera log every perception topic
belongs to that camera. A topic that cannot be tied to any camera of a
multi-camera log is reported, never dropped silently.

Matching (per camera): on the messages' own stamps when most carry one
(nearest stamp within a tolerance of about half the perception period);
otherwise causally on log time: the first message logged at or after the
frame, within the lag measured from the log (median offset) plus one period.
"""

from __future__ import annotations

import bisect
import itertools
import re
import statistics
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from logscan.describe.base import DescribeContext
from logscan.describe.semantics import JSON_KEYS, Annotation
from logscan.records import LogInfo

#: Topic segments / tokens that say nothing about which camera it is.
GENERIC_TOKENS = frozenset(
    {
        "camera",
        "cameras",
        "cam",
        "image",
        "images",
        "img",
        "image_raw",
        "image_rect",
        "image_color",
        "image_rect_color",
        "image_mono",
        "compressed",
        "compresseddepth",
        "theora",
        "raw",
        "rect",
        "color",
        "colour",
        "rgb",
        "bgr",
        "mono",
        "video",
        "sensor",
        "sensors",
        "optical",
        "frame",
        "link",
        "perception",
        "detection",
        "detections",
        "detector",
        "objects",
        "object",
        "scene",
        "annotations",
        "annotation",
        "json",
        "vision",
        "out",
        "output",
        "msg",
        "msgs",
        "topic",
        "tracks",
        "tracking",
        "result",
        "results",
        "noisy",
        "exact",
    }
)
#: Causal matching accepts a message logged this much before its frame (recorder reordering).
CAUSAL_SLACK_NS = 2_000_000
#: A stamp this far from its log time is on another clock: lag unmeasured.
OTHER_CLOCK_NS = 60_000_000_000
#: Offsets above this are gaps in the perception stream, not lag.
MAX_LAG_NS = 2_000_000_000

_SPLIT = re.compile(r"[/_\-.\s]+")


def camera_keys(cameras: Sequence[str]) -> dict[str, frozenset[str]]:
    """Per camera topic, the short names that tell it apart from every other camera."""
    raw: dict[str, set[str]] = {}
    for cam in cameras:
        keys: set[str] = set()
        for seg in cam.lower().strip("/").split("/"):
            if seg and seg not in GENERIC_TOKENS:
                keys.add(seg)
            keys.update(t for t in _SPLIT.split(seg) if t and t not in GENERIC_TOKENS)
        raw[cam] = keys
    counts = Counter(k for keys in raw.values() for k in keys)
    return {cam: frozenset(k for k in keys if counts[k] == 1) for cam, keys in raw.items()}


def _tokens(text: str) -> set[str]:
    low = text.lower().strip("/")
    out = {seg for seg in low.split("/") if seg}
    out.update(t for t in _SPLIT.split(low) if t)
    return out


def resolve_camera(
    ref: str,
    cameras: Sequence[str],
    keys: Mapping[str, frozenset[str]],
    frame_ids: Mapping[str, str],
    *,
    from_header: bool = False,
) -> tuple[str, str] | None:
    """The camera a message's reference names, and how: ``topic``, ``frame_id`` or ``name``."""
    ref = ref.strip()
    if not ref:
        return None
    for cam in cameras:
        if ref == cam or ref.rstrip("/") == cam:
            return cam, "topic"
    if ref.startswith("/"):
        hits = [cam for cam in cameras if cam.startswith(ref.rstrip("/") + "/")]
        if len(hits) == 1:
            return hits[0], "topic"
    hits = [cam for cam in cameras if frame_ids.get(cam) == ref]
    if len(hits) == 1:
        return hits[0], "frame_id"
    hits = [cam for cam in cameras if ref.lower() in keys.get(cam, ())]
    if len(hits) == 1:
        return hits[0], "frame_id" if from_header else "name"
    toks = _tokens(ref)
    hits = [cam for cam in cameras if toks & keys.get(cam, frozenset())]
    if len(hits) == 1:
        return hits[0], "frame_id" if from_header or "frame" in ref.lower() else "name"
    return None


def topic_camera(
    topic: str, cameras: Sequence[str], keys: Mapping[str, frozenset[str]]
) -> str | None:
    """The one camera a perception topic's name points at (``/perception/front/scene``)."""
    toks = _tokens(topic) - GENERIC_TOKENS
    hits = [cam for cam in cameras if toks & keys.get(cam, frozenset())]
    return hits[0] if len(hits) == 1 else None


def message_camera(
    ann: Annotation,
    cameras: Sequence[str],
    keys: Mapping[str, frozenset[str]],
    frame_ids: Mapping[str, str],
) -> tuple[str | None, str, str | None]:
    """(camera, how, unresolved reference) for one message; camera is None when unnamed."""
    for ref, header in ((ann.camera, False), (ann.frame_id, True)):
        if ref:
            hit = resolve_camera(ref, cameras, keys, frame_ids, from_header=header)
            if hit is not None:
                return hit[0], hit[1], None
    ref = ann.camera or ann.frame_id
    return None, "", ref


@dataclass(slots=True)
class CameraMatch:
    """How one camera's frames are matched to its perception messages."""

    camera: str
    topic: str | None
    association: str
    annotations: list[Annotation] = field(default_factory=list)
    match_by: str = "none"
    lag_ns: int | None = None
    tolerance_ns: int = 0
    warnings: list[str] = field(default_factory=list)
    keys: list[int] = field(default_factory=list)
    items: list[Annotation] = field(default_factory=list)

    def prepare(
        self,
        camera_times: Sequence[int],
        camera_period_ns: int | None,
        tolerance_ns: int | None,
        where: str,
        mode: str = "auto",
    ) -> None:
        """Choose stamp or log-time matching, measure the lag, derive the tolerance, index.

        ``mode``: ``auto`` (stamps when at least half the messages carry one),
        ``stamp`` or ``log_time``.
        """
        anns = self.annotations
        if self.topic is None:
            return
        stamped = [(a.stamp_ns, a) for a in anns if a.stamp_ns is not None]
        items: list[tuple[int, Annotation]]
        cam_times = sorted(int(t) for t in camera_times)
        if cam_times and len(cam_times) > 1 and camera_period_ns is None:
            camera_period_ns = _median_diff(cam_times)
        use_stamps = len(stamped) * 2 >= len(anns) if mode == "auto" else mode == "stamp"
        if anns and use_stamps and not stamped:
            self.warnings.append(
                f"{where}: {self.topic} carries no stamps: matched on log time instead"
            )
            use_stamps = False
        if anns and use_stamps:
            self.match_by = "stamp"
            lag = int(statistics.median(a.log_time_ns - s for s, a in stamped))
            if abs(lag) > OTHER_CLOCK_NS:
                self.warnings.append(
                    f"{where}: {self.topic} stamps are {lag / 1e9:.0f} s from their log times "
                    "(another clock): lag not measured"
                )
                items = list(stamped)
            else:
                self.lag_ns = lag
                items = [
                    (a.stamp_ns if a.stamp_ns is not None else a.log_time_ns - lag, a) for a in anns
                ]
            period = _median_diff(sorted(k for k, _ in items))
            if tolerance_ns is None:
                parts = [p for p in (period, camera_period_ns) if p]
                if not parts:
                    tolerance_ns = 100_000_000
                else:
                    perc = period or camera_period_ns or 0
                    cam = camera_period_ns or period or 0
                    tolerance_ns = int(0.5 * perc + 0.25 * cam)
                tolerance_ns = min(max(tolerance_ns, 5_000_000), 500_000_000)
        else:
            self.match_by = "log_time"
            items = [(a.log_time_ns, a) for a in anns]
            times = sorted(k for k, _ in items)
            offsets = []
            for c in cam_times:
                i = bisect.bisect_left(times, c - CAUSAL_SLACK_NS)
                if i < len(times) and times[i] - c <= MAX_LAG_NS:
                    offsets.append(max(0, times[i] - c))
            self.lag_ns = int(statistics.median(offsets)) if offsets else None
            period = _median_diff(times)
            if tolerance_ns is None:
                step = max(p for p in (period, camera_period_ns, 0) if p is not None)
                if self.lag_ns is None:
                    tolerance_ns = max(step * 2, 200_000_000)
                else:
                    extra = min(max(step, 20_000_000), 1_000_000_000)
                    tolerance_ns = self.lag_ns + extra
        self.tolerance_ns = int(tolerance_ns)
        items.sort(key=lambda kv: kv[0])
        self.keys = [int(k) for k, _ in items]
        self.items = [a for _, a in items]

    def match(self, t_ns: int, stamp_ns: int | None) -> Annotation | None:
        """The message describing a frame logged at ``t_ns`` (header ``stamp_ns``), if any."""
        if not self.keys:
            return None
        if self.match_by == "stamp":
            t = stamp_ns if stamp_ns is not None and stamp_ns > 0 else t_ns
            i = bisect.bisect_left(self.keys, t)
            best: tuple[int, int] | None = None
            for j in (i - 1, i):
                if 0 <= j < len(self.keys):
                    d = abs(self.keys[j] - t)
                    if d <= self.tolerance_ns and (best is None or d < best[0]):
                        best = (d, j)
            return self.items[best[1]] if best else None
        i = bisect.bisect_left(self.keys, t_ns - CAUSAL_SLACK_NS)
        if i < len(self.keys) and self.keys[i] - t_ns <= self.tolerance_ns:
            return self.items[i]
        return None


def _median_diff(sorted_times: Sequence[int]) -> int | None:
    diffs = [b - a for a, b in itertools.pairwise(sorted_times) if b > a]
    return int(statistics.median(diffs)) if diffs else None


def camera_period(info: LogInfo, camera: str) -> int | None:
    """A camera's mean message period from the topic table, if it has one."""
    for t in info.topics:
        if t.name == camera and t.rate_hz:
            return int(1e9 / t.rate_hz)
    return None


def usable(anns: list[Annotation]) -> list[Annotation]:
    """Messages that say something about the scene: readable, and not only unlabelled objects."""
    return [a for a in anns if a.error is None and (a.objects or not a.skipped_objects)]


def note_topic(
    topic: str,
    anns: list[Annotation],
    where: str,
    notes: dict[str, list[str]],
    unnamed: dict[str, list[str]],
    context: DescribeContext,
) -> None:
    """Count what could not be read on a topic (one warning line each)."""
    bad = [a for a in anns if a.error is not None]
    out = notes.setdefault(topic, [])
    n_undecodable, first = context.undecodable.get(topic, (0, ""))
    if n_undecodable:
        out.append(
            f"{where}: {n_undecodable} messages on {topic!r} could not be decoded "
            f"(first: {first}); they describe no frame"
        )
    if bad:
        out.append(
            f"{where}: {len(bad)} of {len(anns)} messages on {topic!r} unreadable "
            f"(first: {bad[0].error}); they describe no frame"
        )
    skipped = sum(a.skipped_objects for a in anns)
    if skipped:
        out.append(
            f"{where}: {skipped} objects on {topic!r} without a readable label (tried "
            f"{', '.join(JSON_KEYS['label'])}): map it with [describe.annotations.json] label = PATH"
        )
    unnamed[topic] = list(dict.fromkeys(i for a in anns for i in a.unnamed_ids))


__all__ = [
    "GENERIC_TOKENS",
    "CameraMatch",
    "camera_keys",
    "camera_period",
    "message_camera",
    "note_topic",
    "resolve_camera",
    "topic_camera",
    "usable",
]
