"""The scan's stages behind one protocol and one cache policy.

A :class:`Stage` maps a batch of items to outputs. It names its cache
namespace, a fingerprint of what computes (describer, detector bundle, monitor),
the content keys an item's output is stored under, and ``compute``.
:func:`cached_map` is the only place a stage's cache is read or written: an item
whose keys all hit is decoded, the rest are computed in one call and stored.
describe (:class:`DescribeStage`), detect (:class:`DetectStage`, one per
detector kind so image detectors share one backbone pass) and judge
(:class:`JudgeStage`) all run through it. The cascade and fusion policies that decide
between them are in :mod:`logscan.pipeline.policies`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

from logscan import __version__
from logscan.cache import make_key
from logscan.codec import description_from_json, description_to_json
from logscan.records import Frame, Reason, SceneDescription, Verdict

if TYPE_CHECKING:
    import numpy as np

    from logscan.describe.base import DescribeContext, Describer
    from logscan.detectors import DetectorBundle
    from logscan.detectors.base import BaseDetector
    from logscan.detectors.features import FeatureExtractor
    from logscan.llm import Monitor

#: Namespaces of the shared cache.
NS_DESCRIBE = "describe"
NS_DETECT = "detect"
NS_FEATURES = "features"


def threshold_of(det: BaseDetector) -> float:
    """A fitted detector's decision threshold (its ``offset_``): the one place the scan reads it.

    A score flags when ``score - offset_ > 0``, i.e. ``score > threshold_of(det)``.
    """
    return float(det.offset_)


# --------------------------------------------------------------------------- describe
@runtime_checkable
class _CachedDescriber(Protocol):
    """A describer whose descriptions are costly (a model per frame) and cached by fingerprint."""

    expensive: bool

    @property
    def fingerprint(self) -> str: ...


def describe_fingerprint(describer: Describer) -> str | None:
    """The cache fingerprint of a describer whose descriptions are cached, else ``None``."""
    if isinstance(describer, _CachedDescriber) and describer.expensive:
        return str(describer.fingerprint)
    return None


class DescribeStage:
    """Frames -> scene descriptions, cached: by frame digest where the describer is costly
    (a model), by the log's content, camera and time where it reads the log's perception.

    A describer that relates each frame to the ones before it over another describer's
    output (``relations``: a ``source`` and a ``relate(frames, descriptions, context)``)
    is split: the source's descriptions are what is cached (under the source's own
    fingerprint, if it is costly), and ``relate`` runs on every batch in :meth:`finish`,
    hits included, so a cached frame still sees the frames before it in this scan.
    What is cached, and under which key, follows from the describer
    (:func:`describe_fingerprint`).
    """

    namespace = NS_DESCRIBE

    def __init__(self, describer: Describer, context: DescribeContext) -> None:
        source: Describer | None = getattr(describer, "source", None)
        relate = getattr(describer, "relate", None)
        self._relate = relate if source is not None and callable(relate) else None
        if source is not None and self._relate is not None:
            describer = source
        self.describer = describer
        self.context = context
        self._fingerprint = describe_fingerprint(describer)
        #: A describer that reads only the log's messages (no pixels, no model call) is
        #: cached by the log's content: a rescan after a verdict (new detectors, same
        #: log) describes no frame again.
        self._logged: str | None = None if describer.needs_images else str(describer.fingerprint)
        self._logs: dict[str, str] = {}

    @property
    def fingerprint(self) -> str:
        return self._fingerprint or self.describer.name

    def keys(self, item: Frame) -> tuple[str, ...] | None:
        if self._fingerprint is not None:  # costly: the frame's content is the key
            return (make_key(NS_DESCRIBE, self._fingerprint, item.digest),)
        if self._logged is None:
            return None
        # from the log's own perception: what was logged around the frame decides, so the
        # log's content fingerprint, the camera and the frame's time are the key
        return (
            make_key(
                NS_DESCRIBE, "logged", __version__, self._logged, self._log_key(item.log),
                item.topic, item.t_ns, item.digest,
            ),
        )  # fmt: skip

    def _log_key(self, log: str) -> str:
        key = self._logs.get(log)
        if key is None:
            from pathlib import Path

            from logscan.pipeline.fingerprint import log_fingerprint

            try:
                key = log_fingerprint(Path(log))
            except OSError:
                key = f"unreadable:{log}"  # never equal to a content fingerprint
            self._logs[log] = key
        return key

    def compute(self, items: Sequence[Frame]) -> list[SceneDescription]:
        return list(self.describer.describe(items, self.context))

    def finish(
        self, items: Sequence[Frame], outs: list[SceneDescription]
    ) -> list[SceneDescription]:
        return outs if self._relate is None else list(self._relate(items, outs, self.context))

    def encode(self, out: SceneDescription) -> tuple[bytes, ...]:
        return (json.dumps(description_to_json(out), separators=(",", ":")).encode(),)

    def decode(self, values: Sequence[bytes]) -> SceneDescription:
        return description_from_json(json.loads(values[0]))


# --------------------------------------------------------------------------- detect
DetectorKind = Literal["image", "text"]


@dataclass(frozen=True)
class DetectItem:
    """What a detector scores: a frame's image or its (observed) description."""

    frame: Frame
    description: SceneDescription


#: One detector's output for one item: its raw score and, where it flagged, its reasons.
Scored = tuple[float, tuple[Reason, ...]]


class DetectStage:
    """One detector kind of a bundle: item -> per detector of that kind, its raw score and,
    when the score is past the detector's threshold, the detector's ``explain()`` reasons.

    Both are cached under one key per detector and content, which names the bundle's
    fingerprint and the detector's threshold: a warm rescan reads them back, a refitted
    or recalibrated detector computes them again.
    """

    namespace = NS_DETECT
    #: Bumped when what a stored value holds changes (v2: the score and its reasons).
    VALUE_FORMAT = "score+reasons-v2"

    def __init__(self, bundle: DetectorBundle, kind: DetectorKind, names: Sequence[str]) -> None:
        self.bundle = bundle
        self.kind = kind
        self.names = tuple(names)
        #: Backbone features computed for the scores: backbone key -> frame digest -> pooled.
        self.computed: dict[tuple[object, ...], dict[str, object]] = {}

    @property
    def fingerprint(self) -> str:
        return str(self.bundle.fingerprint)

    def content(self, item: DetectItem) -> str:
        return item.frame.digest if self.kind == "image" else item.description.detector_digest()

    def keys(self, item: DetectItem) -> tuple[str, ...]:
        c = self.content(item)
        return tuple(
            make_key(
                NS_DETECT,
                self.fingerprint,
                self.VALUE_FORMAT,
                n,
                repr(threshold_of(self.bundle.detectors[n])),
                c,
            )
            for n in self.names
        )

    def compute(self, items: Sequence[DetectItem]) -> list[tuple[Scored, ...]]:
        # The batch's backbone features, computed once for the scores and the reasons.
        features: dict = {}
        if self.kind == "image":
            from logscan.models import prepare_image

            batch: list = [prepare_image(it.frame.image) for it in items]
            fresh = self.bundle.score_images(batch, names=list(self.names), features=features)
            for key, feats in features.items():  # for a FeatureStage of the same backbone
                self.computed.setdefault(key, {}).update(
                    zip((it.frame.digest for it in items), feats.pooled, strict=True)
                )
        else:
            batch = [it.description for it in items]
            fresh = {n: self.bundle.score(n, batch) for n in self.names}
        import numpy as np

        cols = [np.asarray(fresh[n], dtype=np.float64) for n in self.names]
        why: list[dict[int, tuple[Reason, ...]]] = []
        for n, col in zip(self.names, cols, strict=True):
            threshold = threshold_of(self.bundle.detectors[n])
            over = [i for i in range(len(items)) if col[i] > threshold]
            got = self.bundle.explain(n, batch, over, features=features) if over else []
            why.append(
                {
                    i: tuple(_in_frame(r, items[i].frame, batch[i]) for r in rs)
                    for i, rs in zip(over, got, strict=True)
                }
            )
        return [
            tuple((float(c[i]), w.get(i, ())) for c, w in zip(cols, why, strict=True))
            for i in range(len(items))
        ]

    def encode(self, out: tuple[Scored, ...]) -> tuple[bytes, ...]:
        return tuple(
            json.dumps({"score": float(v), "reasons": [r.to_json() for r in rs]}).encode()
            for v, rs in out
        )

    def decode(self, values: Sequence[bytes]) -> tuple[Scored, ...]:
        out = []
        for v in values:
            d = json.loads(v)
            out.append((float(d["score"]), tuple(Reason.from_json(r) for r in d["reasons"])))
        return tuple(out)


def _in_frame(reason: Reason, frame: Frame, scored: object) -> Reason:
    """``reason`` as the scan keeps it: its box in the frame's pixels (image detectors see a
    downscaled copy); its heat map is a coarse grid over the whole frame, kept as it is.

    A reason that names an object phrase (a text detector's) is kept without a box: it is
    cached by the description's text, which frames with the same objects elsewhere share, so
    :func:`logscan.intervals.flag_reasons` takes its box from each frame's own description.
    """
    box = None if reason.phrase is not None else reason.box
    width = getattr(scored, "shape", (0, frame.width))[1]  # the image the detector saw
    if box is not None and width != frame.width:
        k = frame.width / width
        box = (box[0] * k, box[1] * k, box[2] * k, box[3] * k)
    return reason if box == reason.box else dataclasses.replace(reason, box=box)


# --------------------------------------------------------------------------- features
class FeatureStage:
    """Frames -> the backbone's pooled features, for the sinks that keep them (the frame
    index), cached by frame digest under the extractor's identity.

    ``known`` holds the features the image detectors computed for this batch with the same
    backbone (:attr:`DetectStage.computed`): those are taken as they are, so a frame goes
    through the backbone once per scan, and not at all when its features are cached.
    Stored as float16 (the index keeps them so).
    """

    namespace = NS_FEATURES
    VALUE_FORMAT = "pooled-f16-v1"

    def __init__(
        self, extractor: FeatureExtractor, known: Mapping[str, object] | None = None
    ) -> None:
        self.extractor = extractor
        self.known = dict(known or {})
        self._fingerprint = json.dumps(extractor.identity(), sort_keys=True)

    @property
    def backbone_key(self) -> tuple[object, ...]:
        """The key :meth:`FeatureDetector.backbone_key` gives a detector of this backbone."""
        x = self.extractor
        return (x.weights_path, x.image_size, x.normalisation, x.runtime)

    @property
    def fingerprint(self) -> str:
        return self._fingerprint

    def keys(self, item: Frame) -> tuple[str, ...]:
        return (make_key(NS_FEATURES, self._fingerprint, self.VALUE_FORMAT, item.digest),)

    def compute(self, items: Sequence[Frame]) -> list[np.ndarray]:
        import numpy as np

        from logscan.models import prepare_image

        out: list[np.ndarray | None] = [
            None if (k := self.known.get(it.digest)) is None else np.asarray(k, dtype=np.float32)
            for it in items
        ]
        todo = [i for i, o in enumerate(out) if o is None]
        if todo:
            pooled = self.extractor.extract([prepare_image(items[i].image) for i in todo]).pooled
            for i, row in zip(todo, pooled, strict=True):
                out[i] = np.asarray(row, dtype=np.float32)
        return [o for o in out if o is not None]

    def encode(self, out: np.ndarray) -> tuple[bytes, ...]:
        import numpy as np

        return (np.asarray(out, dtype=np.float16).tobytes(),)

    def decode(self, values: Sequence[bytes]) -> np.ndarray:
        import numpy as np

        return np.frombuffer(values[0], dtype=np.float16).astype(np.float32)


# --------------------------------------------------------------------------- judge
class JudgeStage:
    """Observed descriptions -> LLM verdicts.

    The monitor stores every answer itself, one entry per ensemble sample and
    prompt variant (a per-description key cannot express that), so this stage
    declares no keys: :func:`cached_map` always hands its items to ``compute``
    and the monitor's own cache answers; its statistics count those hits.
    """

    namespace = "llm"

    def __init__(self, monitor: Monitor) -> None:
        self.monitor = monitor

    @property
    def fingerprint(self) -> str:
        return str(self.monitor.backend.name)

    def keys(self, item: SceneDescription) -> tuple[str, ...] | None:
        return None

    def compute(self, items: Sequence[SceneDescription]) -> list[Verdict]:
        return list(self.monitor.judge(list(items)))

    def encode(self, out: Verdict) -> tuple[bytes, ...]:
        return ()

    def decode(self, values: Sequence[bytes]) -> Verdict:
        raise NotImplementedError("JudgeStage outputs are cached by the monitor")


__all__ = [
    "NS_DESCRIBE",
    "NS_DETECT",
    "NS_FEATURES",
    "DescribeStage",
    "DetectItem",
    "DetectStage",
    "FeatureStage",
    "JudgeStage",
    "Scored",
    "describe_fingerprint",
    "threshold_of",
]
