"""The LLM step of one log: which of its frames are asked about (observed ones, behind the
cascade), asked through the monitor or taken from the budgeted plan (:mod:`.llm_plan`),
and what the monitor did, counted into the log's tally.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from logscan.llm.streaming import totals
from logscan.pipeline._batching import batched
from logscan.pipeline.cached import cached_map
from logscan.pipeline.records import LogTally, ScoredFrame
from logscan.pipeline.run import monitor_work, verdict_progress
from logscan.pipeline.stages import JudgeStage, threshold_of
from logscan.records import Verdict

if TYPE_CHECKING:
    from logscan.detectors import DetectorBundle
    from logscan.pipeline.context import ScanContext

#: MonitorStats fields summed into LogStats as ``llm_<field>``.
_LLM_COUNTERS = ("requests", "retried", "failed", "skipped_by_breaker", "cache_hits", "undetermined")  # fmt: skip


def judge_rows(
    ctx: ScanContext,
    tally: LogTally,
    name: str,
    profile: str,
    bundle: DetectorBundle | None,
    rows: Sequence[ScoredFrame],
) -> list[Verdict | None]:
    """Ask the LLM about the observed frames of log ``name`` (behind the cascade, where it
    is on); its counters, models, warnings and breaker go to ``tally``.

    An unobserved frame is never sent: the LLM would judge an empty text as a
    normal scene. It keeps no verdict and counts in ``llm_skipped_unobserved``.
    """
    plan = ctx.llm_plan
    if not ctx.judges or not rows:
        return [None] * len(rows)
    ask = [i for i, row in enumerate(rows) if row.description.observed]
    tally.add("llm_skipped_unobserved", len(rows) - len(ask))
    if ctx.cascade is not None and bundle is not None:
        worth = [i for i in ask if ctx.cascade.worth_asking(rows[i].scores, bundle.detectors)]
        tally.add("llm_skipped_by_cascade", len(ask) - len(worth))
        ask = worth
    verdicts: list[Verdict | None] = [None] * len(rows)
    if plan is not None:  # llm.budget: ranked over every log, asked ahead (llm_plan.py)
        if plan.collecting:
            dets = bundle.detectors if bundle is not None else {}
            plan.collect(profile, rows, ask, {d: threshold_of(x) for d, x in dets.items()})
            return verdicts
        planned, counts = plan.verdicts_for(name, profile, rows, ask)
        for i, pv in zip(ask, planned, strict=True):
            verdicts[i] = pv
            if pv is not None and pv.model:
                tally.llm_models.add(f"{pv.backend}:{pv.model}")
        for k, n in counts.items():
            tally.add(k, n)
        monitor = ctx.monitor(profile)
        tally.llm_breaker = (monitor.tripped or "") if monitor is not None else ""
        return verdicts
    monitor = ctx.monitor(profile)
    if monitor is None:
        return verdicts
    ctx.progress.stage("llm", len(ask))
    stage = JudgeStage(monitor)
    answered: list[Verdict] = []
    with (
        monitor_work(monitor, _LLM_COUNTERS) as work,
        verdict_progress(monitor, ctx.progress) as judged,
    ):
        for chunk in batched(iter(ask), max(64, 8 * ctx.settings.llm_concurrency)):
            was = judged[0]
            got, _ = cached_map(stage, [rows[i].description for i in chunk], ctx.cache)
            answered.extend(got)
            # frames answered from the cache, or sharing a description, never reach it
            ctx.progress.frames_done(max(0, len(chunk) - (judged[0] - was)))
    for i, v in zip(ask, answered, strict=True):
        verdicts[i] = v
        if v.model:
            tally.llm_models.add(f"{v.backend}:{v.model}")
    for k, n in work.counters.items():
        tally.add(k, n)
    for k, n in totals(work.records).items():
        tally.add(k, n)
    tally.warnings.extend(work.warnings)
    tally.llm_breaker = monitor.tripped or ""
    return verdicts


__all__ = ["judge_rows"]
