"""The monitor's bookkeeping: its counters, one answer, and answers combined into a verdict.

Split from :mod:`logscan.llm.monitor`, which asks; this module only records
and combines. An :class:`Answer` is one ensemble member's reply (parsed or
not, with its label probability and how that was read); :func:`combine` turns
the members of one description into a :class:`~logscan.records.Verdict`.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Awaitable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from logscan.llm.parse import ParsedAnswer, parse_answer
from logscan.records import ObjectVerdict, Verdict, VerdictLabel

T = TypeVar("T")


@dataclass
class MonitorStats:
    """What one monitor did.

    ``requests``: requests sent to the backend (retries, format fallbacks, label
    scoring and capability probes included); ``retried``: how many were retries;
    ``failed``: answers that failed for good (``errors`` is the same count, kept
    for old readers); ``skipped_by_breaker``: answers not asked because the
    breaker was open; ``label_scored``: answers whose overall label probability
    came from a label-scoring request; ``label_outside_top_k``: scoring requests
    where neither label was among the top tokens (then the answer is parsed, or
    the verdict is undetermined); ``probe_requests``: requests of the
    label-scoring probe; ``n_requests``: requests that asked for several
    samples at once (``n``); ``not_asked_budget``: descriptions the budget left unasked.
    """

    descriptions: int = 0
    requests: int = 0
    retried: int = 0
    failed: int = 0
    skipped_by_breaker: int = 0
    cache_hits: int = 0
    dedup_hits: int = 0
    empty: int = 0
    undetermined: int = 0
    errors: int = 0
    label_scored: int = 0
    label_outside_top_k: int = 0
    probe_requests: int = 0
    n_requests: int = 0
    #: descriptions not sent because the LLM budget was spent
    not_asked_budget: int = 0


@dataclass(frozen=True, slots=True)
class Answer:
    """One ensemble member's reply.

    ``scored``: the label-scoring method that gave ``p_anomaly`` (empty when it
    came from the answer's own token stream, or there is none); ``note``: why a
    label could not be scored (kept in the verdict's error when nothing else
    could be read).
    """

    parsed: ParsedAnswer | None
    raw: str
    p_anomaly: float | None
    cached: bool
    error: str | None = None
    model: str = ""
    scored: str = ""
    note: str = ""


def with_label(text: str, score_prefix: str, label_word: str, profile: str) -> ParsedAnswer | None:
    """Parse an answer whose overall label was scored, not written: the label line appended.

    The per-object blocks the model did write (a truncated answer, one without
    the overall line) are kept; ``None`` when not even that reads.
    """
    return parse_answer(f"{text.rstrip()}\n{score_prefix} {label_word}", profile)


def scored_note(method: str, p: float) -> str:
    return f"[overall label scored from the label logprobs ({method}): P(anomaly) = {p:.3f}]"


def run_sync(coro: Awaitable[T]) -> T:
    """Run ``coro`` to completion from sync code, also when a loop already runs here."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return asyncio.run(coro)  # type: ignore[arg-type]
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = asyncio.run(coro)  # type: ignore[arg-type]
        except BaseException as err:  # pragma: no cover - re-raised below
            box["error"] = err

    t = threading.Thread(target=target)
    t.start()
    t.join()
    if "error" in box:
        raise box["error"]
    value: T = box["value"]
    return value


def combine(answers: Sequence[Answer], backend: str, model: str) -> Verdict:
    """One verdict from the members' answers: majority label, mean P(anomaly) (or vote share)."""
    good = [a for a in answers if a.parsed is not None]
    if not good:
        first = answers[0]
        error = first.error or "the answer could not be parsed"
        if first.note and not first.error:
            error = f"{error}; {first.note}"
        return Verdict(
            label="undetermined",
            score=None,
            raw=first.raw,
            cached=False,
            error=error,
            backend=backend,
            model=model,
        )
    probs = [a.p_anomaly for a in good]
    votes = [a.parsed.label == "anomaly" for a in good if a.parsed is not None]
    if all(p is not None for p in probs):
        score = sum(p for p in probs if p is not None) / len(probs)
    else:
        score = sum(votes) / len(votes)
    label: VerdictLabel = "anomaly" if sum(votes) * 2 >= len(votes) and any(votes) else "normal"
    lead = good[0]
    assert lead.parsed is not None
    objects: tuple[ObjectVerdict, ...] = lead.parsed.objects
    raw = lead.raw
    if len(answers) > 1:
        raw = (
            f"{raw}\n[ensemble: {sum(votes)}/{len(votes)} anomaly votes over {len(answers)} orders]"
        )
    return Verdict(
        label=label,
        score=float(min(1.0, max(0.0, score))),
        objects=objects,
        raw=raw,
        cached=all(a.cached for a in good),
        error=None,
        backend=backend,
        model=lead.model or model,
    )


__all__ = ["Answer", "MonitorStats", "combine", "run_sync", "scored_note", "with_label"]
