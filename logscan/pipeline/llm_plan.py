"""The LLM budget across a scan: every log's frames ranked together, the most uncertain asked first.

With ``llm.budget`` set, the scan first runs its logs up to the LLM stage
(sample, describe, detect: what the cache makes cheap the second time) and
collects the frames the LLM would be asked about; it ranks their descriptions
by :func:`~logscan.llm.budget.uncertainty` (nearest a fast detector's
threshold, then flagged, then the rest) and asks the monitor in that order
while the budget lasts. The logs are then scanned as usual, and each frame
takes its verdict from this plan: a frame whose description was not asked has
no verdict (the scan finishes without the LLM there, as behind the cascade)
and is listed in ``run.json["llm"]["budget"]``. Answers are cached, so a rescan
with a larger budget asks only what was not asked before.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan.pipeline.records import ScoredFrame
from logscan.pipeline.run import NullProgress, monitor_work, verdict_progress
from logscan.records import SceneDescription, Verdict

if TYPE_CHECKING:
    from logscan.llm.budget import Budget, BudgetMeter
    from logscan.pipeline.context import ScanContext

#: Descriptions judged per monitor call (one event loop each).
CHUNK = 64
#: Frames listed by name in run.json (the counts are always complete).
LISTED = 5000
#: The monitor's counters the ranked pass hands to the first log asked about (each log
#: counts its own undetermined verdicts).
_PLAN_COUNTERS = ("requests", "retried", "failed", "skipped_by_breaker", "cache_hits")


@dataclass
class _Candidate:
    rank: tuple[int, float]
    profile: str
    description: SceneDescription


@dataclass
class LLMPlan:
    """What the budget let the LLM answer (see the module docstring)."""

    budget: Budget
    collecting: bool = True
    candidates: dict[tuple[str, str], _Candidate] = field(default_factory=dict)
    verdicts: dict[tuple[str, str], Verdict | None] = field(default_factory=dict)
    meter: BudgetMeter | None = None
    asked: list[dict[str, Any]] = field(default_factory=list)
    not_asked: list[dict[str, Any]] = field(default_factory=list)
    frames_asked: int = 0
    frames_not_asked: int = 0
    #: The LLM counters of the ranked pass, added once to the first log judged after it.
    work: dict[str, int] = field(default_factory=dict)
    records: list[Any] = field(default_factory=list)

    # -- the first pass: collect ------------------------------------------------------------
    def collect(
        self,
        profile: str,
        rows: Sequence[ScoredFrame],
        ask: Iterable[int],
        thresholds: Mapping[str, float],
    ) -> None:
        from logscan.llm.budget import uncertainty

        for i in ask:
            d = rows[i].description
            rank = uncertainty(rows[i].scores, thresholds)
            key = (profile, d.digest())
            old = self.candidates.get(key)
            if old is None or rank < old.rank:
                self.candidates[key] = _Candidate(rank, profile, d)

    # -- between the passes: ask ------------------------------------------------------------
    def ask(self, ctx: ScanContext) -> None:
        """Judge the collected descriptions most uncertain first while the budget lasts."""
        from logscan.llm.budget import BudgetMeter
        from logscan.llm.monitor import NOT_ASKED_BUDGET

        self.collecting = False
        self.meter = meter = BudgetMeter(self.budget)
        ranked = sorted(self.candidates.items(), key=lambda kv: kv[1].rank)
        profiles = list(dict.fromkeys(c.profile for _, c in ranked))
        counters: dict[str, int] = {}
        for profile in profiles:
            monitor = ctx.monitor(profile)
            if monitor is None:
                continue
            todo = [(k, c) for k, c in ranked if c.profile == profile]
            monitor.budget = meter
            ctx.progress.stage("llm", len(todo))
            try:
                with (
                    monitor_work(monitor, _PLAN_COUNTERS) as work,
                    verdict_progress(monitor, ctx.progress),
                ):
                    for at in range(0, len(todo), CHUNK):
                        chunk = todo[at : at + CHUNK]
                        got = monitor.judge([c.description for _, c in chunk])
                        for (key, _), v in zip(chunk, got, strict=True):
                            spent = v.label == "undetermined" and (v.error or "").startswith(
                                NOT_ASKED_BUDGET
                            )
                            self.verdicts[key] = None if spent else v
                        if monitor.tripped:
                            break
            finally:
                monitor.budget = None
                meter.pause()
            for k, n in work.counters.items():
                counters[k] = counters.get(k, 0) + n
            self.records.extend(work.records)
        from logscan.llm.streaming import totals

        self.work = {**counters, **totals(self.records)}

    # -- the second pass: each log's verdicts -------------------------------------------
    def verdicts_for(
        self, log: str, profile: str, rows: Sequence[ScoredFrame], ask: Sequence[int]
    ) -> tuple[list[Verdict | None], dict[str, int]]:
        """The plan's verdict for each frame of ``ask`` (``None``: not asked) and the log's
        counters (the ranked pass's work goes to the first log asked about)."""
        out: list[Verdict | None] = []
        counts = {"llm_not_asked_budget": 0, "llm_undetermined": 0}
        for i in ask:
            row = rows[i]
            v = self.verdicts.get((profile, row.description.digest()))
            out.append(v)
            where = {"log": log, "topic": row.topic, "t_ns": row.t_ns}
            if v is None:
                counts["llm_not_asked_budget"] += 1
                self.frames_not_asked += 1
                if len(self.not_asked) < LISTED:
                    self.not_asked.append(where)
            else:
                counts["llm_undetermined"] += int(v.label == "undetermined")
                self.frames_asked += 1
                if len(self.asked) < LISTED:
                    self.asked.append(where)
        if ask and self.work:
            for k, n in self.work.items():
                counts[k] = counts.get(k, 0) + n
            self.work = {}
        return out, counts

    def summary(self) -> dict[str, Any]:
        """``run.json["llm"]["budget"]``."""
        meter = self.meter.summary() if self.meter is not None else {"budget": str(self.budget)}
        return {
            **meter,
            "frames_asked": self.frames_asked,
            "frames_not_asked": self.frames_not_asked,
            "asked": self.asked,
            "not_asked": self.not_asked,
        }


def plan_llm(ctx: ScanContext, paths: Sequence[Path], names: Sequence[str]) -> LLMPlan | None:
    """Rank and ask the LLM ahead of the scan when ``llm.budget`` is set (else ``None``)."""
    from logscan.errors import ConfigError
    from logscan.pipeline.log_scan import scan_one

    budget = ctx.settings.llm_budget
    if budget is None or not ctx.judges or not paths:
        return None
    if ctx.settings.executor != "local":
        raise ConfigError(
            f"llm.budget needs scan.executor = 'local', not {ctx.settings.executor!r}"
        )
    plan = LLMPlan(budget)
    ctx.describer  # noqa: B018 - built once, shared with the first pass
    ctx.backend()
    first = dataclasses.replace(ctx, progress=NullProgress(), llm_plan=plan)
    for path, name in zip(paths, names, strict=True):
        scan_one(first, path, name, ())  # a log that fails says so in the real pass
    plan.ask(ctx)
    return plan


__all__ = ["LLMPlan", "plan_llm"]
