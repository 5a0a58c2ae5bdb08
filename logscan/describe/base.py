"""The describer contract: frames in, ordered scene descriptions out.

A describer turns sampled camera frames into :class:`SceneDescription` records,
one per frame and in the same order, each with a ``state`` saying what it could
see, and says per camera how it describes that camera (:meth:`Describer.links`).
``DescribeContext`` carries what a describer may need besides pixels: the log's
topic table, its perception / task / scene topics (perception streamed from the
log at each use, see :class:`LogMessages`), and the log
times and frame ids of the cameras (for lag measurement and ``frame_id``
association); :func:`load_context` builds it from an open log.
"""

from __future__ import annotations

import json
import numbers
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from logscan.errors import DescribeError, LogscanError
from logscan.records import Frame, LogInfo, Message, PerceptionLink, SceneDescription

if TYPE_CHECKING:
    from logscan.sections import DescribeConfig

#: Message types (any spelling) that name a perception pipeline, preloaded for ``info``.
VISION_INFO_SUFFIX = "VisionInfo"


@dataclass(frozen=True, slots=True)
class DescribeContext:
    """The log a batch of frames came from, with its preloaded small topics.

    ``camera_times``: per camera topic, the log times of all its messages (what
    the lag of log-time matched perception is measured against);
    ``camera_frame_ids``: per camera topic, the ``header.frame_id`` of its
    frames, where known; ``undecodable``: per topic, how many messages the
    reader could not decode (and the first error). Both are optional: without ``camera_times`` a describer
    measures lag on the frames it is given. ``memo`` holds what describers derive
    from the context once (their per-camera plans), keyed by the describer's
    configuration.
    """

    info: LogInfo
    #: Per topic, its decoded messages in log order; iterate them, do not index them
    #: (:class:`LogMessages` reads a perception topic from the log at each iteration).
    messages: Mapping[str, Iterable[Message]] = field(default_factory=dict)
    camera_times: Mapping[str, Sequence[int]] = field(default_factory=dict)
    camera_frame_ids: Mapping[str, str] = field(default_factory=dict)
    #: Per topic, (count, first error) of messages the reader could not decode.
    undecodable: Mapping[str, tuple[int, str]] = field(default_factory=dict)
    memo: dict[Any, Any] = field(default_factory=dict, compare=False, repr=False)


@runtime_checkable
class Describer(Protocol):
    """Turns frames into scene descriptions (same length and order as ``frames``).

    ``links`` says, per camera of the log, where its descriptions come from
    (a perception topic and how it is associated and matched, a model, or
    nothing): one :class:`PerceptionLink` per camera topic, in topic order.
    ``needed_topics`` names the topics to preload besides :func:`context_topics`
    (e.g. a configured perception topic outside ``/perception/``).

    A describer says what it is in class variables, so the scan never probes it:
    ``expensive`` (a model call per frame: the scan caches its descriptions by
    frame digest under ``fingerprint``), ``needs_images`` (it reads pixels, so
    frames must be decoded; perception describers read only logged messages).
    ``fingerprint`` is everything its descriptions depend on besides the frame
    (a cache key part). ``Options`` is the frozen dataclass of its
    ``[describe.<name>]`` table; ``from_config`` builds it from ``[describe]``.
    """

    name: ClassVar[str]
    expensive: ClassVar[bool]
    needs_images: ClassVar[bool]
    Options: ClassVar[type]

    @classmethod
    def from_config(cls, section: DescribeConfig) -> Describer:
        """The describer ``section`` (``[describe]`` with its ``[describe.<name>]``) describes."""
        ...

    @property
    def fingerprint(self) -> str: ...

    def describe(
        self, frames: Sequence[Frame], context: DescribeContext
    ) -> list[SceneDescription]: ...

    def links(self, context: DescribeContext) -> tuple[PerceptionLink, ...]: ...

    def needed_topics(self, info: LogInfo) -> list[str]: ...


def history_ns(describer: Describer) -> int:
    """How far back in the log a frame's description depends on earlier frames (a
    describer's optional ``history_ns``; 0 for one that describes each frame alone)."""
    return max(0, int(getattr(describer, "history_ns", 0) or 0))


def context_topics(info: LogInfo) -> list[str]:
    """The topics a describer reads besides the cameras: perception, task, scene, VisionInfo."""
    return [
        t.name
        for t in info.topics
        if t.role in ("perception", "task", "scene") or t.msgtype.endswith(VISION_INFO_SUFFIX)
    ]


class LogMessages(Mapping[str, Iterable[Message]]):
    """The context topics of an open log, by topic: each value is iterable again.

    Small topics (task, scene, ``VisionInfo``) are read once and kept; perception
    topics, which grow with the log, are read and decoded each time they are
    iterated and never kept, so a describer holds only what it parses out of them
    (its memo) and an hour-long log costs no more decoded messages than a minute.
    Messages that cannot be decoded are counted into ``undecodable`` (per topic:
    count and first error) when a topic has been read to its end the first time.
    """

    def __init__(
        self,
        log: Any,
        streamed: Sequence[str],
        kept: Mapping[str, Sequence[Message]],
        undecodable: dict[str, tuple[int, str]],
    ) -> None:
        self._log = log
        self._kept = dict(kept)
        self._streamed = [t for t in streamed if t not in self._kept]
        self._undecodable = undecodable
        self._counted: set[str] = set()

    def __getitem__(self, topic: str) -> Iterable[Message]:
        if topic in self._kept:
            return self._kept[topic]
        if topic in self._streamed:
            return _Streamed(self, topic)
        raise KeyError(topic)

    def __iter__(self) -> Iterator[str]:
        return iter([*self._kept, *self._streamed])

    def __len__(self) -> int:
        return len(self._kept) + len(self._streamed)

    def read(self, topic: str) -> Iterator[Message]:
        """Decode ``topic``'s messages from the log, in log order."""
        return _decoded(self._log, [topic], self._undecodable, self._counted)


class _Streamed:
    """One streamed topic of :class:`LogMessages`: each iteration reads it again."""

    def __init__(self, owner: LogMessages, topic: str) -> None:
        self._owner, self._topic = owner, topic

    def __iter__(self) -> Iterator[Message]:
        return self._owner.read(self._topic)


def _decoded(
    log: Any, topics: Sequence[str], undecodable: dict[str, tuple[int, str]], counted: set[str]
) -> Iterator[Message]:
    """The decoded messages of ``topics``, in log order. A message that cannot be decoded is
    skipped (one bad message must not hide the others); once the whole pass is read, each
    topic not ``counted`` yet gets its count of them (and the first error) in ``undecodable``."""
    bad: dict[str, tuple[int, str]] = {}
    for raw in log.raw_messages(list(topics)):
        try:
            data = log.decode(raw)
        except LogscanError as err:
            n, first = bad.get(raw.topic, (0, str(err)))
            bad[raw.topic] = (n + 1, first)
            continue
        yield Message(raw.topic, raw.msgtype, raw.log_time_ns, data)
    for topic in topics:
        if topic not in counted:
            counted.add(topic)
            if topic in bad:
                undecodable[topic] = bad[topic]


def load_context(
    log: Any, info: LogInfo | None = None, extra_topics: Sequence[str] = ()
) -> DescribeContext:
    """Build the :class:`DescribeContext` of an open log reader (use it while the log is open).

    The context topics (:func:`context_topics`, plus ``extra_topics`` that are in
    the log, e.g. a configured perception topic) become a :class:`LogMessages`:
    task, scene and ``VisionInfo`` topics read now, perception topics read when a
    describer iterates them. Also read: every camera's message log times (from
    the reader's index) and the ``frame_id`` of each camera's first message. A
    camera whose times or frame id cannot be read is left out of those maps (the
    describer then measures on the frames it is given).
    """
    info = info if info is not None else log.info
    names = {t.name for t in info.topics}
    topics = list(dict.fromkeys([*context_topics(info), *(t for t in extra_topics if t in names)]))
    role = {t.name: t for t in info.topics}
    small = [
        t
        for t in topics
        if t not in extra_topics
        and (role[t].role in ("task", "scene") or role[t].msgtype.endswith(VISION_INFO_SUFFIX))
    ]
    undecodable: dict[str, tuple[int, str]] = {}
    kept: dict[str, list[Message]] = {t: [] for t in small}
    if small:
        for m in _decoded(log, small, undecodable, set()):
            kept[m.topic].append(m)
    messages = LogMessages(log, [t for t in topics if t not in kept], kept, undecodable)
    times: dict[str, Sequence[int]] = {}
    frame_ids: dict[str, str] = {}
    for cam in info.topics_with_role("camera"):
        try:
            times[cam.name] = [int(t) for t in log.message_times(cam.name)]
        except (LogscanError, OSError, ValueError, AttributeError):
            continue
        try:
            for _, raw in log.fetch(cam.name, [0]):
                if isinstance(raw, LogscanError):  # an unreadable first frame: no frame id
                    break
                fid = field_of(log.decode(raw), "header.frame_id", "frame_id")
                if isinstance(fid, str) and fid:
                    frame_ids[cam.name] = fid
                break
        except (LogscanError, OSError, ValueError, AttributeError, IndexError):
            pass
    return DescribeContext(info, messages, times, frame_ids, undecodable)


def model_links(info: LogInfo, source: str) -> tuple[PerceptionLink, ...]:
    """Links of a describer that describes every camera from pixels (``association="model"``)."""
    return tuple(
        PerceptionLink(camera=t.name, topic=None, source=source, association="model")
        for t in info.topics_with_role("camera")
    )


_MISSING = object()
#: Dotted field names split once (``field_of`` runs for every field of every message).
_PARTS: dict[str, tuple[str, ...]] = {}
#: Per type, whether it is a Mapping (an ABC check on every field read costs more than
#: the read).
_MAPPING: dict[type, bool] = {}


def field_of(obj: Any, *names: str, default: Any = None) -> Any:
    """Return the first present field among ``names`` of an object or a mapping.

    Decoded messages come as rosbags / mcap-ros objects, protobuf messages or JSON
    namespaces; this reads any of them the same way. Dotted names walk nested fields.
    """
    for name in names:
        parts = _PARTS.get(name)
        if parts is None:
            parts = _PARTS[name] = tuple(name.split("."))
        cur: Any = obj
        for part in parts:
            kind = type(cur)
            mapping = _MAPPING.get(kind)
            if mapping is None:
                if len(_MAPPING) > 4096:  # message classes made per log: keep it bounded
                    _MAPPING.clear()
                mapping = _MAPPING[kind] = isinstance(cur, Mapping)
            cur = cur.get(part, _MISSING) if mapping else getattr(cur, part, _MISSING)
            if cur is None or cur is _MISSING:
                break
        if cur is not None and cur is not _MISSING:
            return cur
    return default


def as_sequence(value: Any) -> list[Any]:
    """A message's repeated field (list, tuple, protobuf container, numpy array) as a list."""
    if value is None or isinstance(value, (str, bytes)):
        return []
    try:
        return list(value)
    except TypeError:
        return []


def to_namespace(value: Any) -> Any:
    """Wrap parsed JSON in attribute namespaces (lists stay lists)."""
    if isinstance(value, dict):
        return SimpleNamespace(**{str(k): to_namespace(v) for k, v in value.items()})
    if isinstance(value, list):
        return [to_namespace(v) for v in value]
    return value


def stamp_to_ns(stamp: Any) -> int | None:
    """A stamp in ns: ROS 2 (``sec``/``nanosec``), ROS 1 (``secs``/``nsecs``), protobuf
    (``seconds``/``nanos``), an integer of nanoseconds, or a float with a fraction (seconds).

    Zero or negative stamps (a header nobody filled) are ``None``.
    """
    if stamp is None or isinstance(stamp, bool):
        return None
    if isinstance(stamp, numbers.Real) and not isinstance(stamp, numbers.Integral):
        stamp = float(stamp)
        if stamp != stamp:  # NaN
            return None
        ns = round(stamp * 1e9) if stamp != int(stamp) else int(stamp)
        return ns if ns > 0 else None
    if isinstance(stamp, numbers.Integral):
        value = int(stamp)
        return value if value > 0 else None
    sec = field_of(stamp, "sec", "secs", "seconds")
    nsec = field_of(stamp, "nanosec", "nsecs", "nsec", "nanos", default=0)
    if sec is None:
        return None
    try:
        ns = int(sec) * 1_000_000_000 + int(nsec)
    except (TypeError, ValueError):
        return None
    return ns if ns > 0 else None


def plain(value: Any) -> Any:
    """JSON decoded into namespaces (JSON channels) back into dicts and lists."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, SimpleNamespace):
        return {k: plain(v) for k, v in vars(value).items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def json_payload(message: Message) -> Any | None:
    """The parsed JSON of a ``std_msgs/String`` (``.data`` holds the text) or a JSON message,
    as plain dicts and lists (text is parsed into them; a decoded message is converted)."""
    data = message.data
    text = field_of(data, "data")
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8", "replace")
    if isinstance(text, str):
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    if isinstance(data, (Mapping, SimpleNamespace)):
        return plain(data)
    return None


_CONTROL = re.compile(r"[\x00-\x1f\x7f]+")


def clean_text(value: Any, limit: int = 200) -> str:
    """Log text made safe for one description line: no control chars, bounded length."""
    text = _CONTROL.sub(" ", str(value if value is not None else "")).strip()
    text = " ".join(text.split())
    return text[:limit]


def check_lengths(name: str, frames: Sequence[Frame], out: Sequence[SceneDescription]) -> None:
    """Guard the contract: one description per frame."""
    if len(out) != len(frames):
        raise DescribeError(
            f"{name!r} describer returned {len(out)} descriptions for {len(frames)} frames"
        )


__all__ = [
    "VISION_INFO_SUFFIX",
    "DescribeContext",
    "Describer",
    "LogMessages",
    "as_sequence",
    "check_lengths",
    "clean_text",
    "context_topics",
    "field_of",
    "history_ns",
    "json_payload",
    "load_context",
    "model_links",
    "plain",
    "stamp_to_ns",
    "to_namespace",
]
