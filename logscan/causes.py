"""Causes: flagged intervals grouped by what flagged them, across every log of a run.

A long drive flags the same ordinary thing again and again (every speed-limit sign on a
pole). A reviewer decides once per *cause*, not once per interval. An interval's cause is

* its **dominant detector** (the one furthest past its threshold),
* the **flagged phrase** of its strongest text reason (the embedding detector's object
  phrase, with the relations that place it: "stop sign on a van on the road"), and
* the **nearest nominal** phrase that reason names.

Intervals whose phrases are near-identical in MiniLM's embedding space (cosine distance
at most ``max_distance``, by default the distance between two wordings of one thing,
``detect.embedding.threshold_floor`` = 0.085) form one cause, by complete linkage: every
pair in a cause is that close, so a chain of small steps never joins two different
things. "stop sign on a van" and "stop sign on the pole by the road" share words, not a
cause (distance 0.36). Intervals no text detector explained (only image detectors
flagged them) are grouped, per dominant detector, by the backbone features of their
peak frames: two are one cause when their peaks are as close as a peak is to the frame
beside it in its own interval (the median of that drift over the intervals grouped),
again by complete linkage. An interval whose frames could not be read stays single.

Causes are computed by the scan from its intervals and kept in ``run.json["causes"]``;
a rescan whose intervals and phrases are unchanged reuses them without loading the
text encoder (:func:`causes_for`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan.records import Interval

if TYPE_CHECKING:
    from logscan.review import Review, Verdict

#: Near-identical phrases: at most this cosine distance (MiniLM's wording noise, q90).
MAX_DISTANCE = 0.085
#: Bumped when the grouping rule changes (stored causes are then computed again).
CAUSES_VERSION = 1


@dataclass(frozen=True)
class CauseInput:
    """What one flagged interval contributes to its cause."""

    key: str
    interval_id: int
    log: str
    topic: str
    start_ns: int
    end_ns: int
    peak_t_ns: int
    peak_ratio: float
    detector: str
    phrase: str | None
    nearest: str | None


@dataclass(frozen=True)
class Cause:
    """Flagged intervals one decision covers."""

    #: Stable id (``c-`` and 10 hex digits of the detector and the representative phrase).
    id: str
    #: Its number in this run (1 = the most intervals).
    number: int
    detector: str
    #: The representative flagged phrase (the cause's medoid); ``None`` for an image-only cause.
    phrase: str | None
    nearest: str | None
    #: Every distinct phrase in the cause, most frequent first.
    phrases: tuple[str, ...]
    intervals: tuple[str, ...]
    interval_ids: tuple[int, ...]
    logs: tuple[str, ...]
    start_ns: int
    end_ns: int
    peak_ratio: float

    @property
    def size(self) -> int:
        return len(self.intervals)

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("phrases", "intervals", "interval_ids", "logs"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Cause:
        return cls(
            id=str(d["id"]),
            number=int(d["number"]),
            detector=str(d["detector"]),
            phrase=d.get("phrase"),
            nearest=d.get("nearest"),
            phrases=tuple(str(p) for p in d.get("phrases") or ()),
            intervals=tuple(str(k) for k in d["intervals"]),
            interval_ids=tuple(int(i) for i in d.get("interval_ids") or ()),
            logs=tuple(str(x) for x in d.get("logs") or ()),
            start_ns=int(d["start_ns"]),
            end_ns=int(d["end_ns"]),
            peak_ratio=float(d.get("peak_ratio") or 0.0),
        )


def _ratio(score: float, offset: float) -> float:
    return float(score) / float(offset) if offset else float(score)


def cause_input(iv: Interval) -> CauseInput:
    """An interval's dominant detector and its strongest phrase-bearing reason."""
    reasons = list(iv.reasons)
    best = max(reasons, key=lambda r: _ratio(r.score, r.offset), default=None)
    worded = next((r for r in reasons if r.phrase), None)  # reasons are strongest first
    return CauseInput(
        key=iv.key,
        interval_id=int(iv.id),
        log=iv.log,
        topic=iv.topic,
        start_ns=int(iv.start_ns),
        end_ns=int(iv.end_ns),
        peak_t_ns=int(iv.peak_t_ns),
        peak_ratio=float(iv.peak_score),
        detector=best.detector if best is not None else (iv.detectors[0] if iv.detectors else "?"),
        phrase=worded.phrase if worded is not None else None,
        nearest=worded.nearest if worded is not None else None,
    )


def inputs_digest(inputs: Sequence[CauseInput], max_distance: float) -> str:
    """What a run's causes are computed from (reused by a rescan while it is unchanged)."""
    doc = [CAUSES_VERSION, max_distance, sorted((i.key, i.detector, i.phrase) for i in inputs)]
    return hashlib.sha256(json.dumps(doc).encode("utf-8")).hexdigest()


def _cause_id(detector: str, phrase: str | None, key: str) -> str:
    text = f"{detector}\0{phrase}" if phrase else f"{detector}\0{key}"
    return "c-" + hashlib.sha256(text.encode("utf-8")).hexdigest()[:10]


def _clusters(phrases: Sequence[str], embed: Callable[[list[str]], Any], max_d: float) -> list[int]:
    """A cluster label per phrase: complete linkage on cosine distance, cut at ``max_d``."""
    import numpy as np

    distinct = sorted(set(phrases))
    if len(distinct) == 1:
        return [0] * len(phrases)
    v = np.asarray(embed(distinct), dtype=np.float64)
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    d = np.clip(1.0 - v @ v.T, 0.0, 2.0)
    np.fill_diagonal(d, 0.0)
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    z = linkage(squareform(d, checks=False), method="complete")
    labels = fcluster(z, t=max_d, criterion="distance")
    of = dict(zip(distinct, (int(x) for x in labels), strict=True))
    return [of[p] for p in phrases]


#: An image-only interval's peak frame: its backbone feature vector, and its cosine
#: distance to the frame beside it in the interval (``None``: a one-frame interval).
ImageFeature = tuple[Any, float | None]


def _image_clusters(keys: Sequence[str], features: Mapping[str, ImageFeature]) -> list[int]:
    """A cluster label per interval key: complete linkage on the cosine distance of the
    peak frames' features, cut at the median drift between adjacent frames."""
    import numpy as np

    drifts = [float(x) for k in keys if (x := features[k][1]) is not None]
    if len(keys) < 2 or not drifts:
        return list(range(len(keys)))
    v = np.stack([np.asarray(features[k][0], dtype=np.float64).ravel() for k in keys])
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    d = np.clip(1.0 - v @ v.T, 0.0, 2.0)
    np.fill_diagonal(d, 0.0)
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    z = linkage(squareform(d, checks=False), method="complete")
    return [int(x) for x in fcluster(z, t=float(np.median(drifts)), criterion="distance")]


def group_causes(
    inputs: Sequence[CauseInput],
    embed: Callable[[list[str]], Any],
    max_distance: float = MAX_DISTANCE,
    image_features: Mapping[str, ImageFeature] | None = None,
) -> list[Cause]:
    """Group flagged intervals into causes, the largest first (see the module doc);
    ``image_features`` (by interval key) are the peak frames of image-only intervals."""
    worded = [i for i in inputs if i.phrase]
    groups: dict[tuple[str, str, int], list[CauseInput]] = {}
    if worded:
        labels = _clusters([str(i.phrase) for i in worded], embed, max_distance)
        for i, label in zip(worded, labels, strict=True):
            groups.setdefault(("text", "", label), []).append(i)
    feats = image_features or {}
    unworded = [x for x in inputs if not x.phrase]
    for k, i in enumerate(x for x in unworded if x.key not in feats):
        groups[("single", i.key, k)] = [i]  # no frame to compare: single
    for det in sorted({x.detector for x in unworded if x.key in feats}):
        members = [x for x in unworded if x.key in feats and x.detector == det]
        for i, label in zip(members, _image_clusters([m.key for m in members], feats), strict=True):
            groups.setdefault(("image", det, label), []).append(i)
    causes = [_cause(members, embed) for members in groups.values()]
    causes.sort(key=lambda c: (-c.size, -c.peak_ratio, c.id))
    return [replace(c, number=n) for n, c in enumerate(causes, start=1)]


def _cause(members: list[CauseInput], embed: Callable[[list[str]], Any]) -> Cause:
    members = sorted(members, key=lambda i: (i.log, i.topic, i.start_ns))
    counts: dict[str, int] = {}
    for i in members:
        if i.phrase:
            counts[i.phrase] = counts.get(i.phrase, 0) + 1
    phrases = tuple(sorted(counts, key=lambda p: (-counts[p], p)))
    detectors: dict[str, int] = {}
    for i in members:
        detectors[i.detector] = detectors.get(i.detector, 0) + 1
    detector = sorted(detectors, key=lambda d: (-detectors[d], d))[0]
    phrase = phrases[0] if phrases else None
    nearest = next((i.nearest for i in members if i.phrase == phrase and i.nearest), None)
    return Cause(
        id=_cause_id(detector if phrase is None else "text", phrase, members[0].key),
        number=0,
        detector=detector,
        phrase=phrase,
        nearest=nearest,
        phrases=phrases,
        intervals=tuple(i.key for i in members),
        interval_ids=tuple(i.interval_id for i in members),
        logs=tuple(dict.fromkeys(i.log for i in members)),
        start_ns=min(i.start_ns for i in members),
        end_ns=max(i.end_ns for i in members),
        peak_ratio=max(i.peak_ratio for i in members),
    )


def causes_for(
    intervals: Sequence[Interval],
    previous: Mapping[str, Any] | None,
    embed: Callable[[], Callable[[list[str]], Any]],
    max_distance: float = MAX_DISTANCE,
    image_features: Callable[[Sequence[Interval]], Mapping[str, ImageFeature]] | None = None,
) -> dict[str, Any]:
    """``run.json["causes"]`` for a run's intervals: the previous run's causes when their
    inputs are unchanged (no encoder is loaded, no frame read), else grouped now
    (``embed()`` gives the phrase encoder; ``image_features(intervals)`` the peak frames'
    features of the image-only intervals)."""
    inputs = [cause_input(iv) for iv in intervals]
    digest = inputs_digest(inputs, max_distance)
    if previous and previous.get("inputs") == digest and isinstance(previous.get("causes"), list):
        return dict(previous)
    unworded = {i.key for i in inputs if not i.phrase}
    feats: Mapping[str, ImageFeature] = {}
    if image_features is not None and len(unworded) > 1:
        feats = image_features([iv for iv in intervals if iv.key in unworded])
    needs_text = any(i.phrase for i in inputs)
    text = embed() if needs_text else (lambda texts: [])
    causes = group_causes(inputs, text, max_distance, feats) if inputs else []
    return {
        "version": CAUSES_VERSION,
        "inputs": digest,
        "max_distance": max_distance,
        "causes": [c.as_json() for c in causes],
    }


def load_causes(meta: Mapping[str, Any]) -> list[Cause]:
    """The causes a run's ``run.json`` holds (``[]`` for a run scanned before causes)."""
    doc = meta.get("causes")
    if not isinstance(doc, Mapping):
        return []
    return [Cause.from_json(c) for c in doc.get("causes") or ()]


def find_cause(causes: Sequence[Cause], ref: str | int) -> Cause | None:
    """The cause ``ref`` names: its number in this run (``3``) or its id (``c-…``)."""
    text = str(ref).strip()
    if text.isdigit():
        return next((c for c in causes if c.number == int(text)), None)
    key = text if text.startswith("c-") else f"c-{text}"
    return next((c for c in causes if c.id == key), None)


def set_cause_verdict(
    run_dir: str | Path, ref: str | int, verdict: Verdict | None, *, note: str = ""
) -> tuple[Cause, list[Review | None]]:
    """Record ``verdict`` (``accepted`` / ``confirmed``; ``None`` reopens) on every interval of
    cause ``ref`` of the run, each stored as a verdict on its interval, with who and when."""
    from logscan.review import ReviewError, set_verdict

    run_dir = Path(run_dir)
    try:
        meta = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ReviewError(f"{str(run_dir)!r}: not a logscan run directory ({err})") from err
    causes = load_causes(meta if isinstance(meta, dict) else {})
    cause = find_cause(causes, ref)
    if cause is None:
        known = f"causes 1–{len(causes)}" if causes else "no causes (scanned before logscan grouped them: rescan)"  # fmt: skip
        raise ReviewError(f"{str(run_dir)!r}: no cause {str(ref)!r} (this run has {known})")
    reviews = [set_verdict(run_dir, key, verdict, note=note)[1] for key in cause.intervals]
    return cause, reviews


def review_cost(
    logs: Mapping[str, Mapping[str, Any]],
    causes: Sequence[Cause],
    intervals: Sequence[tuple[str, str, str]],
) -> list[dict[str, Any]]:
    """Per profile: hours of log scanned, flagged intervals and distinct causes per hour,
    before verdicts and after them (accepted intervals no longer count).

    ``logs`` is ``run.json["logs"]`` (each with ``profile`` and ``duration_s``);
    ``intervals`` are ``(key, log, review state)`` of the run's flagged intervals.
    """
    cause_of = {k: c.id for c in causes for k in c.intervals}
    out = []
    for profile in sorted({str(m.get("profile") or "?") for m in logs.values()}):
        names = {n for n, m in logs.items() if str(m.get("profile") or "?") == profile}
        hours = sum(float(logs[n].get("duration_s") or 0.0) for n in names) / 3600.0
        rows = [r for r in intervals if r[1] in names]
        after = [r for r in rows if r[2] != "accepted"]

        def n_causes(rs: Sequence[tuple[str, str, str]]) -> int:
            return len({cause_of.get(r[0], r[0]) for r in rs})

        def per_hour(n: int, hours: float = hours) -> float | None:
            return n / hours if hours > 0 else None

        out.append(
            {
                "profile": profile,
                "logs": len(names),
                "hours": hours,
                "intervals": len(rows),
                "causes": n_causes(rows),
                "intervals_h": per_hour(len(rows)),
                "causes_h": per_hour(n_causes(rows)),
                "after_intervals_h": per_hour(len(after)),
                "after_causes_h": per_hour(n_causes(after)),
            }
        )
    return out


__all__ = [
    "CAUSES_VERSION",
    "MAX_DISTANCE",
    "Cause",
    "CauseInput",
    "ImageFeature",
    "cause_input",
    "causes_for",
    "find_cause",
    "group_causes",
    "inputs_digest",
    "load_causes",
    "review_cost",
    "set_cause_verdict",
]
