"""Typed records between the scan's stages and out of ``scan_log``.

``ScoredFrame`` is one sampled frame after describe and detect; ``LogStats`` is
what scanning one log did (counters, one-line warnings and notes), additive with
``+`` so a run's totals are the sum of its logs' — on one machine or returned by
Ray workers; ``LogResult`` is one log's results; ``LogOutcome`` is a log that was
scanned or failed, with the stats of what it did before it failed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from logscan.errors import LogscanError
from logscan.records import FrameResult, Interval, Reason, SceneDescription


@dataclass(frozen=True, slots=True)
class ScoredFrame:
    """One sampled frame after describe and detect (the image is not kept)."""

    topic: str
    t_ns: int
    digest: str
    description: SceneDescription
    #: Raw score per detector; NaN where the detector did not score the frame.
    scores: Mapping[str, float]
    #: Per detector that flagged the frame, its ``explain()`` reasons (cached with the scores).
    reasons: Mapping[str, tuple[Reason, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class LogStats:
    """What scanning one (or, summed, several) logs did. Every counter adds up."""

    describe_computations: int = 0
    detector_computations: int = 0
    detector_cache_hits: int = 0
    llm_requests: int = 0
    llm_retried: int = 0
    llm_failed: int = 0
    llm_skipped_by_breaker: int = 0
    llm_cache_hits: int = 0
    llm_skipped_by_cascade: int = 0
    #: Frames the LLM was not asked about because no perception described them.
    llm_skipped_unobserved: int = 0
    llm_undetermined: int = 0
    #: Frames the LLM was not asked about because its budget was spent (they keep no verdict).
    llm_not_asked_budget: int = 0
    #: What the LLM requests cost: tokens, and times in ms (send to last byte, to the
    #: first token, the server's own where it reports it); requests given up on.
    llm_prompt_tokens: int = 0
    llm_completion_tokens: int = 0
    llm_cached_prompt_tokens: int = 0
    llm_request_ms: int = 0
    llm_ttft_ms: int = 0
    llm_server_ms: int = 0
    llm_abandoned: int = 0
    corrupt_frames: int = 0
    frames: int = 0
    frames_flagged: int = 0
    #: Frames no fused detector observed (``fused_flag`` is null).
    frames_unobserved: int = 0
    frames_described: int = 0
    frames_empty: int = 0
    frames_unmatched: int = 0
    frames_no_source: int = 0
    intervals: int = 0
    logs_images_only: int = 0
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    #: ``backend:model`` of every model that answered.
    llm_models: frozenset[str] = frozenset()
    #: "<endpoint>: <cause>" once the LLM endpoint's circuit breaker opened (the first wins).
    llm_breaker: str = ""

    def __add__(self, other: LogStats) -> LogStats:
        if not isinstance(other, LogStats):
            return NotImplemented
        out: dict[str, Any] = {}
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if f.name == "llm_breaker":
                out[f.name] = a or b
            elif isinstance(a, frozenset):
                out[f.name] = a | b
            else:
                out[f.name] = a + b
        return LogStats(**out)

    @classmethod
    def counter_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.type in ("int", int))

    def counters(self) -> dict[str, int]:
        return {n: int(getattr(self, n)) for n in self.counter_names()}


@dataclass(frozen=True)
class LogResult:
    """One scanned log: its frames, its intervals, what it cost, and its ``run.json`` entry."""

    name: str
    profile: str
    results: tuple[FrameResult, ...]
    intervals: tuple[Interval, ...]
    stats: LogStats
    #: The log's entry under ``run.json["logs"]`` (format, duration, coverage per camera ...).
    meta: Mapping[str, Any] = field(default_factory=dict)
    #: How the LLM endpoint was driven (``Monitor.capabilities()``), where an LLM judged.
    llm_mode: Mapping[str, Any] | None = None

    def shifted(self, offset: int) -> LogResult:
        """The same log with interval ids starting at ``offset`` (ids are unique per run)."""
        if offset == 0:
            return self
        intervals = tuple(dataclasses.replace(iv, id=iv.id + offset) for iv in self.intervals)
        results = tuple(
            r
            if r.interval_id is None
            else dataclasses.replace(r, interval_id=r.interval_id + offset)
            for r in self.results
        )
        return dataclasses.replace(self, results=results, intervals=intervals)


LogState = Literal["scanned", "skipped", "failed"]

#: Why a log is skipped (a group of the report's "What logscan did not scan" section).
SKIP_KINDS = ("empty log", "no camera topic", "no selected camera")


class LogSkipped(LogscanError):
    """Raised by a log's scan when the log holds nothing to scan; ``kind`` is in :data:`SKIP_KINDS`.

    A :class:`LogscanError` for callers of ``scan_log`` that catch only the root;
    ``scan_one`` catches it first and ends the log as skipped, not failed.
    """

    def __init__(self, kind: str, reason: str) -> None:
        if kind not in SKIP_KINDS:
            raise ValueError(f"unknown skip kind {kind!r}")
        super().__init__(reason)
        self.kind, self.reason = kind, reason


@dataclass(frozen=True)
class LogOutcome:
    """How the scan ended a log: its result, the reason it was skipped, or the one-line error it failed with."""

    name: str
    result: LogResult | None
    error: str | None = None
    #: What the log did; for a failed log, what it did before it failed.
    stats: LogStats = field(default_factory=LogStats)
    #: A skipped log: the kind (:data:`SKIP_KINDS`) and its one-line reason.
    skip_kind: str | None = None
    skip_reason: str | None = None

    @property
    def state(self) -> LogState:
        if self.result is not None:
            return "scanned"
        return "skipped" if self.skip_kind is not None else "failed"

    @classmethod
    def skipped(cls, name: str, skip: LogSkipped, stats: LogStats | None = None) -> LogOutcome:
        return cls(name, None, None, stats or LogStats(), skip.kind, skip.reason)


def stats_to_json(stats: LogStats) -> dict[str, Any]:
    """``stats`` as JSON-ready values (what a run's per-log part stores)."""
    d = dataclasses.asdict(stats)
    d["warnings"] = list(stats.warnings)
    d["notes"] = list(stats.notes)
    d["llm_models"] = sorted(stats.llm_models)
    return d


def stats_from_json(d: Mapping[str, Any]) -> LogStats:
    """The inverse of :func:`stats_to_json`; keys it does not know are ignored."""
    own = {f.name for f in dataclasses.fields(LogStats)}
    kw = {k: v for k, v in d.items() if k in own}
    kw["warnings"] = tuple(kw.get("warnings", ()))
    kw["notes"] = tuple(kw.get("notes", ()))
    kw["llm_models"] = frozenset(kw.get("llm_models", ()))
    return LogStats(**kw)


class LogTally:
    """The counters and lines of one log while it is scanned (frozen into LogStats at the end)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.warnings: list[str] = []
        self.notes: list[str] = []
        self.llm_models: set[str] = set()
        self.llm_breaker = ""

    def add(self, name: str, n: int) -> None:
        self.counts[name] = self.counts.get(name, 0) + int(n)

    def stats(self) -> LogStats:
        return LogStats(
            **self.counts,
            warnings=tuple(self.warnings),
            notes=tuple(self.notes),
            llm_models=frozenset(self.llm_models),
            llm_breaker=self.llm_breaker,
        )


__all__ = [
    "SKIP_KINDS",
    "LogOutcome",
    "LogResult",
    "LogSkipped",
    "LogState",
    "LogStats",
    "LogTally",
    "ScoredFrame",
    "stats_from_json",
    "stats_to_json",
]
