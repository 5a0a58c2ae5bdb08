"""Frozen records shared by every stage of logscan.

At the bottom of the package: it imports nothing of logscan (nor numpy, until an array is
made), so every stage can depend on it without cycles. Times are integer nanoseconds (log
time unless a field says otherwise); images are ``uint8`` RGB arrays of shape ``(H, W, 3)``;
boxes are pixel ``(x0, y0, x1, y1)``.
"""

from __future__ import annotations

import base64
import hashlib
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    import numpy as np

#: The role a topic plays for logscan, decided from its message type and name.
TopicRole = Literal["camera", "perception", "task", "scene", "groundtruth", "outcome", "other"]

#: A verdict's label. ``undetermined`` means the model's answer could not be parsed.
VerdictLabel = Literal["normal", "anomaly", "undetermined"]

#: What a describer could see of a frame.
#: ``described``: a perception message (or a model) matched and listed objects;
#: ``empty``: a message matched and listed no objects (an observed empty scene);
#: ``unmatched``: the log has perception for this camera but no message lies within tolerance;
#: ``no_source``: the log has no perception for this camera at all.
#: Only ``described`` and ``empty`` frames are *observed*: text detectors and the LLM score
#: nothing else, and fusion never counts an unobserved frame as normal.
DescriptionState = Literal["described", "empty", "unmatched", "no_source"]
OBSERVED_STATES: frozenset[str] = frozenset({"described", "empty"})

Box = tuple[float, float, float, float]


#: The shortest span a topic's rate is measured over (1 ms): below it, no rate is shown.
MIN_RATE_SPAN_NS = 1_000_000


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic (channel) of a log, as discovery reports it."""

    name: str
    msgtype: str
    count: int
    start_ns: int | None
    end_ns: int | None
    role: TopicRole = "other"
    encoding: str = ""

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate over the topic's span; ``None`` for fewer than two messages or a
        span under :data:`MIN_RATE_SPAN_NS` (800 messages in 2 us are no 400 MHz topic)."""
        if self.count < 2 or self.start_ns is None or self.end_ns is None:
            return None
        span = self.end_ns - self.start_ns
        return (self.count - 1) * 1e9 / span if span >= MIN_RATE_SPAN_NS else None


@dataclass(frozen=True, slots=True)
class LogInfo:
    """What discovery knows about one log without decoding its payloads."""

    path: str
    format: str  # "mcap-ros2", "mcap-ros1", "mcap-protobuf", "mcap-json", "ros1-bag", "ros2-bag", "ros2-db3"
    start_ns: int | None
    end_ns: int | None
    topics: tuple[TopicInfo, ...]
    warnings: tuple[str, ...] = ()
    #: What makes the log unusable although its index reads (no channel has a message
    #: encoding logscan decodes): ``info`` lists it and exits 1, a scan fails it.
    errors: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def topics_with_role(self, role: TopicRole) -> tuple[TopicInfo, ...]:
        return tuple(t for t in self.topics if t.role == role)


@dataclass(frozen=True, slots=True)
class Message:
    """A decoded message of any format.

    ``data`` supports attribute access whatever the source encoding (rosbags and
    mcap-ros2 objects, protobuf messages, JSON wrapped in a namespace).
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: Any


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """One sampled camera frame.

    ``digest`` is the SHA-256 of the raw message payload: the content address
    every cache entry derived from this frame is keyed by. ``encoded`` keeps the
    original compressed bytes (JPEG/PNG) when the source had them, so outputs
    need not re-encode.
    """

    log: str
    topic: str
    t_ns: int
    image: np.ndarray
    digest: str
    stamp_ns: int | None = None
    encoded: bytes | None = None
    encoded_format: str | None = None  # "jpeg" | "png" | None

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])


@dataclass(frozen=True, slots=True)
class EncodedFrame:
    """One sampled camera frame as the bytes of an image file (``logscan frames``).

    ``data`` is the source's own JPEG/PNG stream, checked to decode, or for a raw
    image a lossless PNG of its pixels; ``digest`` is that of the raw message, as in
    :class:`Frame`.
    """

    log: str
    topic: str
    t_ns: int
    data: bytes
    format: str  # "jpeg" | "png"
    digest: str
    stamp_ns: int | None = None


@dataclass(frozen=True, slots=True)
class SceneObject:
    """One object of a scene description."""

    label: str
    predicate: str = ""
    box: Box | None = None
    score: float | None = None
    attributes: Mapping[str, str] = field(default_factory=dict)
    #: The perception stack's tracking id (``vision_msgs/Detection2D.id``): never part of the
    #: phrase; kept for temporal consistency and as rerun's instance key.
    track_id: str | None = None

    @property
    def phrase(self) -> str:
        """The object as the prompt shows it, e.g. ``stop sign on a billboard``."""
        return f"{self.label} {self.predicate}".strip()


@dataclass(frozen=True, slots=True)
class SceneDescription:
    """A frame turned into text: ordered objects plus optional task context.

    ``context`` holds task information (for manipulation, e.g.
    ``{"task": "put the purple blocks in a green bowl", "block_color": "purple",
    "bowl_color": "green"}``). ``source`` names the describer that produced it.
    ``state`` says what the describer could see (:data:`DescriptionState`): an empty
    ``objects`` tuple is an observed empty scene only when ``state == "empty"``;
    ``unmatched`` / ``no_source`` descriptions are unobserved. ``topic`` is the
    perception topic the objects came from, where there is one.
    """

    objects: tuple[SceneObject, ...]
    source: str
    context: Mapping[str, str] = field(default_factory=dict)
    t_ns: int | None = None
    state: DescriptionState = "described"
    topic: str | None = None

    @property
    def observed(self) -> bool:
        """Whether text detectors and the LLM may judge this description."""
        return self.state in OBSERVED_STATES

    @property
    def lines(self) -> tuple[str, ...]:
        return tuple(o.phrase for o in self.objects)

    @property
    def text(self) -> str:
        """Rendered description: one object per line, ``-`` bullets."""
        return "\n".join(f"- {line}" for line in self.lines)

    def digest(self) -> str:
        """Content hash of what a text detector or the LLM sees."""
        h = hashlib.sha256()
        for line in self.lines:
            h.update(line.encode())
            h.update(b"\n")
        for k in sorted(self.context):
            h.update(f"{k}={self.context[k]}\n".encode())
        return h.hexdigest()

    def detector_digest(self) -> str:
        """:meth:`digest` plus what text detectors read beside the text: each object's
        ``motion``, for how long it has held it (``static_s``...) and its ``lane`` (the
        state detector's input: a "pedestrian" standing in the ego lane for 0.5 s and for
        5 s read alike). The LLM reads only the text, so its answers stay keyed by
        :meth:`digest`."""
        motions = []
        for o in self.objects:
            attrs = o.attributes or {}
            motion = str(attrs.get("motion", ""))
            held = attrs.get(f"{motion}_s", "") if motion else ""
            motions.append(f"{motion}/{held}/{attrs.get('lane', '')}" if motion else "")
        if not any(motions):
            return self.digest()
        h = hashlib.sha256(self.digest().encode())
        h.update(("motion:" + "|".join(motions)).encode())
        return h.hexdigest()


@dataclass(frozen=True, slots=True)
class PerceptionLink:
    """How one camera of a log is described: which source, associated how, matched how.

    ``topic`` is ``None`` when no logged perception describes the camera (then
    ``association == "none"``) or when a model describes it from pixels
    (``association == "model"``, ``source`` names the describer). ``lag_ns`` is the
    measured median delay of the perception's log time behind the frame's (``None``
    when unmeasured); ``tolerance_ns`` the largest offset a match may have;
    ``match_by`` whether frames are matched on message stamps or causally on log time.
    ``warnings`` are one-line notes about this camera's perception (e.g. an
    ambiguous association), each naming the log and the topic.
    """

    camera: str
    topic: str | None
    source: str
    association: Literal["topic", "frame_id", "name", "pattern", "single", "model", "none"]
    match_by: Literal["stamp", "log_time", "none"] = "none"
    lag_ns: int | None = None
    tolerance_ns: int = 0
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ObjectVerdict:
    """The LLM's judgement of one object."""

    object: str
    reasoning: str
    anomaly: bool


@dataclass(frozen=True, slots=True)
class Verdict:
    """The LLM monitor's answer for one description.

    ``score`` is in [0, 1]: the probability of the anomaly label from logprobs
    where available, else the anomaly vote fraction of an order ensemble, else
    1.0/0.0 from the label; ``None`` when undetermined.
    """

    label: VerdictLabel
    score: float | None
    objects: tuple[ObjectVerdict, ...] = ()
    raw: str = ""
    backend: str = ""
    model: str = ""
    cached: bool = False
    error: str | None = None

    @property
    def reasons(self) -> tuple[str, ...]:
        return tuple(f"{o.object}: {o.reasoning}" for o in self.objects if o.anomaly)


@dataclass(frozen=True, slots=True)
class DetectorScore:
    """One detector's output for one frame."""

    detector: str
    score: float
    threshold: float
    flag: bool


@dataclass(frozen=True, slots=True)
class Reason:
    """Why one detector scored one sample as it did, for a reviewer.

    ``text`` is the one line a report shows; ``score`` is what the reason is about (the
    sample's score, or the part of it one object gave) against the detector's ``offset``
    (its threshold). Optional: the offending object's ``phrase``, the ``nearest`` nominal
    phrase, the task ``target`` it resembles, its ``box``, and a ``heatmap`` for an overlay:
    a coarse uint8 ``(h, w)`` grid over the whole frame (e.g. the reconstruction error),
    255 where the frame's value is largest (:func:`logscan.detectors.autoencoder.coarse_heatmap`); it is stored (base64
    in :meth:`to_json`) but left out of comparisons.
    """

    detector: str
    text: str
    score: float
    offset: float
    phrase: str | None = None
    nearest: str | None = None
    target: str | None = None
    box: Box | None = None
    heatmap: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready fields (``None`` ones dropped, no heat map)."""
        out: dict[str, Any] = {
            "detector": self.detector,
            "text": self.text,
            "score": float(self.score),
            "offset": float(self.offset),
        }
        for key in ("phrase", "nearest", "target"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.box is not None:
            out["box"] = [float(v) for v in self.box]
        if self.heatmap is not None:
            h, w = self.heatmap.shape
            raw = self.heatmap.astype("uint8", copy=False).tobytes()  # C order, as stored
            out["heatmap"] = {"h": h, "w": w, "u8": base64.b64encode(raw).decode("ascii")}
        return out

    @classmethod
    def from_json(cls, data: Any) -> Reason:
        """The reason :meth:`to_json` wrote; a bare string (older runs) becomes its text."""
        if isinstance(data, str):
            return cls("", " ".join(data.split()), float("nan"), float("nan"))
        if not isinstance(data, Mapping):
            raise ValueError(f"not a reason: {data!r}")
        box = data.get("box")
        return cls(
            detector=str(data.get("detector", "")),
            text=str(data.get("text", "")),
            score=float(data.get("score", float("nan"))),
            offset=float(data.get("offset", float("nan"))),
            phrase=data.get("phrase"),
            nearest=data.get("nearest"),
            target=data.get("target"),
            box=None
            if box is None
            else (float(box[0]), float(box[1]), float(box[2]), float(box[3])),
            heatmap=_heatmap_from_json(data.get("heatmap")),
        )


def _heatmap_from_json(data: Any) -> np.ndarray | None:
    if data is None:
        return None
    import numpy as np

    h, w = int(data["h"]), int(data["w"])
    raw = base64.b64decode(str(data["u8"]), validate=True)
    if len(raw) != h * w:
        raise ValueError(f"heat map of {len(raw)} bytes is not {h}x{w}")
    return np.frombuffer(raw, dtype=np.uint8).reshape(h, w).copy()


@dataclass(frozen=True, slots=True)
class FrameResult:
    """Everything logscan concluded about one sampled frame."""

    log: str
    topic: str
    t_ns: int
    digest: str
    description: SceneDescription | None
    scores: tuple[DetectorScore, ...] = ()
    verdict: Verdict | None = None
    #: ``True`` flagged, ``False`` judged normal, ``None`` unobserved (no fused detector saw it).
    fused_flag: bool | None = False
    interval_id: int | None = None
    #: Why the detectors that flagged this frame (and the LLM, for its anomalous objects) did.
    reasons: tuple[Reason, ...] = ()

    def score_of(self, detector: str) -> DetectorScore | None:
        for s in self.scores:
            if s.detector == detector:
                return s
        return None

    @property
    def flagged_by(self) -> tuple[str, ...]:
        return tuple(s.detector for s in self.scores if s.flag)


@dataclass(frozen=True, slots=True)
class Interval:
    """A run of flagged frames of one camera of one log."""

    id: int
    log: str
    topic: str
    start_ns: int
    end_ns: int
    n_frames: int
    detectors: tuple[str, ...]
    peak_t_ns: int
    peak_score: float
    #: The union of its frames' reasons, strongest (score / threshold) first.
    reasons: tuple[Reason, ...] = ()

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def key(self) -> str:
        """Its stable id (:func:`interval_key`): the same in every run, unlike :attr:`id`."""
        return interval_key(self.log, self.topic, self.start_ns, self.end_ns)


def interval_key(log: str, topic: str, start_ns: int, end_ns: int) -> str:
    """The stable id of an interval: ``iv-`` and 12 hex digits of its log, camera and times.

    ``Interval.id`` numbers one run's intervals (and moves when another log gains one); the
    key does not, so reviews and the outputs a log keeps across rescans name intervals by it.
    """
    text = "\0".join((log, topic, str(int(start_ns)), str(int(end_ns))))
    return "iv-" + hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def as_plain(value: Any) -> Any:
    """Convert records (recursively) to JSON-ready builtins; arrays are dropped."""
    np = sys.modules.get("numpy")  # not loaded: no value is an array
    if np is not None and isinstance(value, np.ndarray):
        return None
    if hasattr(value, "__dataclass_fields__"):
        return {k: as_plain(getattr(value, k)) for k in value.__dataclass_fields__}
    if isinstance(value, Mapping):
        return {str(k): as_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_plain(v) for v in value]
    if np is not None and isinstance(value, np.generic):
        return value.item()
    return value
