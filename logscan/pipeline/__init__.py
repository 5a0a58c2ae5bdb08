"""The scan pipeline: discover -> plan -> (executor: per log scan_log) -> sinks -> ``Run``.

:func:`scan` is the one function the CLI and the Python API both call (``logscan.scan``
is this function; the package is named apart from it, so nothing has to make a module
callable). It
builds the :class:`~logscan.pipeline.context.ScanContext` from the config, finds
the logs (never the nominal set), picks the executor from ``EXECUTORS``, hands
it the output sinks, sums the logs' stats into the summary and lets the sinks
write the run. See docs/architecture.md, "Scan: stages, sinks, executors".
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan._lazy import lazy_getattr
from logscan.cache import Cache
from logscan.config import ScanConfig, load_config
from logscan.errors import ConfigError
from logscan.pipeline.context import ScanContext
from logscan.pipeline.executors import (
    EXECUTORS,
    Executor,
    ExecutorReport,
    ScanJob,
    executor_from_config,
    get_executor,
)
from logscan.pipeline.outcomes import not_scanned
from logscan.pipeline.records import LogOutcome, LogResult, LogStats, ScoredFrame
from logscan.pipeline.run import (
    NullProgress,
    Progress,
    Run,
    ScanSummary,
    default_out,
    inside,
    log_id,
    run_meta,
)
from logscan.pipeline.stages import threshold_of

if TYPE_CHECKING:
    from logscan.outputs.sinks import OutputSink, RecordingSink, ThumbnailSink
    from logscan.pipeline.incremental import Plan
    from logscan.pipeline.log_scan import scan_log, scan_one
    from logscan.pipeline.store import RunStore
    from logscan.search.sink import IndexSink


def _config(config: ScanConfig | Path | str | Mapping[str, Any] | None) -> ScanConfig:
    if isinstance(config, ScanConfig):
        return config
    if isinstance(config, (str, Path)):
        return load_config(Path(config))
    return load_config(None, config)


@dataclass(frozen=True)
class _Outputs:
    """The run's sinks in the order they write; thumbnails and recordings also name their files."""

    sinks: list[OutputSink]
    thumbs: ThumbnailSink | None
    recordings: RecordingSink | None
    index: IndexSink | None = None


def _outputs(ctx: ScanContext, run_dir: Path) -> _Outputs:
    from logscan.outputs.sinks import RecordingSink, ReportSink, TablesSink, ThumbnailSink

    s = ctx.settings
    thumbs = ThumbnailSink(run_dir) if s.thumbnails else None
    recordings = RecordingSink(run_dir) if s.recordings else None
    sinks: list[OutputSink] = [x for x in (thumbs, recordings) if x is not None]
    sinks.append(TablesSink())
    if s.report:
        sinks.append(ReportSink())
    index = None
    if s.index:
        from logscan.search.sink import IndexSink

        index = IndexSink(run_dir, thumbs)
        sinks.append(index)
    return _Outputs(sinks, thumbs, recordings, index)


def _formats() -> str:
    from logscan.logs import FORMATS

    exts = sorted(k for k in FORMATS if k.startswith("."))
    return "looked for " + ", ".join(exts) + " files and ROS 2 bag folders"


def scan(
    path: Path | str,
    config: ScanConfig | Path | str | Mapping[str, Any] | None = None,
    *,
    out: Path | str | None = None,
    progress: Progress | None = None,
    cache: Cache | None = None,
    executor: Executor | None = None,
    verdicts: bool = True,
) -> Run:
    """Scan ``path`` (a log directory or one log) and return the :class:`Run`.

    ``config`` is a :class:`ScanConfig`, a path to ``logscan.toml``, or a mapping of
    dotted overrides (``{"llm.backend": "none", "scan.rate_hz": 2.0}``). ``executor``
    overrides ``scan.executor`` (e.g. a ``RayExecutor`` with its options). Where the run
    directory holds accepted verdicts, the detectors are fitted on the nominal logs plus
    those intervals (:mod:`logscan.pipeline.verdicts`); ``verdicts=False`` ignores them.
    """
    import logging

    root = Path(path)
    if not root.exists():
        raise ConfigError(f"{str(root)!r}: no such file or directory")
    cfg = _config(config)
    run_dir = Path(out) if out else default_out(root)
    taught: list[str] = []
    if verdicts:
        from logscan.pipeline.verdicts import with_verdicts

        cfg, taught = with_verdicts(cfg, root, run_dir, warn=logging.getLogger("logscan").warning)
    ctx = ScanContext.from_config(cfg, cache=cache, progress=progress)
    ctx.models.notes.extend(taught)
    runner = executor if executor is not None else executor_from_config(ctx.settings)
    return _Scan(ctx, root, run_dir, runner).run()


def peak_features(
    ctx: ScanContext, paths: Mapping[str, Path], intervals: Sequence[Any]
) -> dict[str, tuple[Any, float | None]]:
    """The backbone features of each interval's peak frame, and the cosine distance from it
    to the frame beside it in the interval (what :mod:`logscan.causes` groups image-only
    intervals by). A log or frame that cannot be read leaves its interval out (single)."""
    import numpy as np

    from logscan.detectors.features import shared_extractor
    from logscan.errors import LogscanError
    from logscan.logs import open_log

    out: dict[str, tuple[Any, float | None]] = {}
    by_log: dict[str, list[Any]] = {}
    for iv in intervals:
        by_log.setdefault(iv.log, []).append(iv)
    extractor = None
    for log, ivs in by_log.items():
        if log not in paths:
            continue
        try:
            with open_log(paths[log]) as lg:
                # an index reads an interval's frames alone; else one pass per camera serves all
                by_window = lg.indexed and ctx.sampling.time_source == "log"
                passes: dict[str, list[Any]] = {}
                for iv in ivs:
                    window = (int(iv.start_ns), int(iv.end_ns) + 1)
                    if by_window:
                        frames = list(ctx.sampling.frames(lg, iv.topic, window=window))
                    else:
                        if iv.topic not in passes:
                            passes[iv.topic] = list(ctx.sampling.frames(lg, iv.topic))
                        frames = [f for f in passes[iv.topic] if window[0] <= f.t_ns < window[1]]
                    if not frames:
                        continue
                    k = min(range(len(frames)), key=lambda j: abs(frames[j].t_ns - iv.peak_t_ns))
                    pair = [frames[k]] + ([frames[k + 1] if k + 1 < len(frames) else frames[k - 1]]
                                          if len(frames) > 1 else [])  # fmt: skip
                    extractor = extractor or shared_extractor()
                    f = extractor.extract([p.image for p in pair]).pooled.astype(np.float64)
                    f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
                    drift = float(1.0 - f[0] @ f[1]) if len(f) > 1 else None
                    out[iv.key] = (f[0], drift)
        except (LogscanError, ValueError):
            continue
    return out


class _Scan:
    def __init__(self, ctx: ScanContext, root: Path, run_dir: Path, executor: Executor) -> None:
        self.ctx, self.root, self.run_dir, self.executor = ctx, root, run_dir, executor

    def run(self) -> Run:
        """plan -> execute -> commit: which logs need scanning, scan them, keep or write the outputs."""
        from logscan.pipeline.incremental import settings_key
        from logscan.pipeline.store import RunStore

        ctx, start = self.ctx, time.perf_counter()
        paths, names, nominal = self._find()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        outputs = _outputs(ctx, self.run_dir)
        store = RunStore(
            self.run_dir,
            settings_key(ctx, nominal),
            thumbs=outputs.thumbs,
            recordings=outputs.recordings is not None,
            report=ctx.settings.report,
            indexed=outputs.index.indexed() if outputs.index is not None else None,
        )
        self.plan = plan = store.plan(paths, names)  # unchanged logs are not opened
        report = self._execute(plan, store, outputs)
        outcomes = store.outcomes(plan, report.outcomes, names)
        summary = self._summary(outcomes, report, paths, outputs, time.perf_counter() - start)
        ctx.progress.stage("outputs")
        done = [o.result for o in outcomes if o.result is not None]
        path_of = dict(zip(names, paths, strict=True))
        unscanned = not_scanned(outcomes, path_of)
        meta = self.meta(report, summary, done, outputs, unscanned)
        meta["causes"] = self._causes(done, path_of)
        meta["review_cost"] = self._review_cost(done, meta)
        return store.commit(plan, outcomes, meta, outputs.sinks, len(paths))

    def _review_cost(self, done: list[LogResult], meta: dict[str, Any]) -> list[dict[str, Any]]:
        """``run.json["review_cost"]``: intervals and causes per hour of log, per profile,
        before and after the run's verdicts."""
        from logscan.causes import load_causes, review_cost
        from logscan.review import ReviewError, load_reviews

        try:
            reviews = load_reviews(self.run_dir)
        except ReviewError:
            reviews = {}  # the scan says so where it reads them (the report)
        rows = [
            (iv.key, iv.log, reviews[iv.key].verdict if iv.key in reviews else "open")
            for res in done
            for iv in res.intervals
        ]
        return review_cost(meta.get("logs") or {}, load_causes(meta), rows)

    def _causes(self, done: list[LogResult], path_of: Mapping[str, Path]) -> dict[str, Any]:
        """``run.json["causes"]``: the run's flagged intervals grouped by what flagged them
        (the last scan's grouping where its intervals are unchanged: no encoder is loaded)."""
        import json

        from logscan.causes import causes_for

        try:
            previous = json.loads((self.run_dir / "run.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            previous = {}
        old = previous.get("causes") if isinstance(previous, dict) else None

        def encoder() -> Any:
            from logscan.detectors.text import shared_encoder

            return shared_encoder().encode

        ivs = [iv for res in done for iv in res.intervals]
        return causes_for(
            ivs, old, encoder, image_features=lambda todo: peak_features(self.ctx, path_of, todo)
        )

    def _find(self) -> tuple[list[Path], list[str], Path | None]:
        """The logs to scan (never the nominal set), their names in the run, the nominal set."""
        from logscan.logs import find_logs

        nominal = self.ctx.models.nominal_dir(self.root)
        paths = [p for p in find_logs(self.root) if not inside(p, nominal)]
        return paths, [log_id(p, self.root) for p in paths], nominal

    def _execute(self, plan: Plan, store: RunStore, outputs: _Outputs) -> ExecutorReport:
        """Scan the logs the plan names on the executor; each is stored as it finishes."""
        job = ScanJob(
            self.ctx,
            self.root,
            plan.scan_paths,
            plan.scan_names,
            outputs.sinks,
            first_interval_id=plan.next_interval_id(),
            on_log_done=lambda o: self._store(store, outputs, o),
        )
        self.ctx.progress.logs_planned(len(plan.scan_paths), len(plan.reused) + len(plan.skipped))
        if self.ctx.settings.llm_budget is not None and plan.scan_paths:
            from logscan.pipeline.llm_plan import plan_llm  # most uncertain frames first

            self.ctx.llm_plan = plan_llm(self.ctx, plan.scan_paths, plan.scan_names)
        # nothing to scan: no executor starts (a Ray cluster, an LLM endpoint's probe)
        return self.executor.run(job) if plan.scan_paths else ExecutorReport([])

    def _summary(
        self,
        outcomes: list[LogOutcome],
        report: ExecutorReport,
        paths: list[Path],
        outputs: _Outputs,
        wall_s: float,
    ) -> ScanSummary:
        errors = list(report.errors)
        if not paths:  # never a silent success: nothing was scanned
            errors.append(f"{str(self.root)!r}: no log found to scan ({_formats()})")
        summary = ScanSummary.of(
            outcomes,
            logs=len(paths),
            errors=errors,
            warnings=report.warnings,
            notes=[
                *self.ctx.models.notes,
                *self.plan.notes,
                *(outputs.recordings.notes if outputs.recordings else ()),
                *(outputs.index.notes if outputs.index else ()),
            ],
            wall_s=wall_s,
        )
        summary.logs_reused = len(self.plan.reused)
        summary.logs_rescanned = len(report.outcomes)
        summary.logs_removed = len(self.plan.removed)
        return summary

    def _detectors(self, profile: str) -> dict[str, Any]:
        """``run.json["detectors"]`` entries of ``profile``'s loaded bundle."""
        bundle = self.ctx.models.loaded().get(profile)
        out: dict[str, Any] = {}
        if bundle is None:
            return out
        for d in self.ctx.settings.detectors.get(profile, ()):
            if d in bundle.detectors:
                det = bundle.detectors[d]
                out[d] = {
                    "threshold": threshold_of(det),
                    "kind": det.kind,
                    "fingerprint": bundle.fingerprint,
                    "nominal": det.calibration_summary(),
                }
        return out

    def _store(self, store: RunStore, outputs: _Outputs, outcome: LogOutcome) -> None:
        """Keep a finished log as a per-log part of the run (what a rescan reuses)."""
        res = outcome.result
        recording = outputs.recordings.recordings.get(outcome.name) if outputs.recordings else None
        store.save(
            outcome,
            detectors={res.profile: self._detectors(res.profile)} if res is not None else {},
            models=self.ctx.models.describe_models() if res is not None else (),
            recording=recording if res is not None else None,
        )
        if outputs.index is not None and res is not None:
            outputs.index.stored(outcome.name, res.profile, store.parts.digest(outcome.name))

    def meta(
        self,
        report: ExecutorReport,
        summary: ScanSummary,
        done: list[LogResult],
        outputs: _Outputs,
        unscanned: list[dict[str, Any]],
    ) -> dict[str, Any]:
        ctx, s = self.ctx, self.ctx.settings
        detectors: dict[str, Any] = {}
        for profile in ctx.models.loaded():
            for d, entry in self._detectors(profile).items():
                detectors.setdefault(d, {})[profile] = entry
        for d, by_profile in self.plan.detectors().items():  # what the reused logs were scored by
            for profile, entry in by_profile.items():
                detectors.setdefault(d, {}).setdefault(profile, entry)
        llm_models = sorted(sum((o.stats for o in report.outcomes), LogStats()).llm_models)
        mode = report.llm_mode or next((r.llm_mode for r in done if r.llm_mode), None)
        llm: dict[str, Any] = {
            "backend": s.llm_backend,
            "kind": s.llm_kind,
            "models": llm_models,
            "cascade": ctx.cascade is not None,
            **({"mode": dict(mode)} if mode else {}),
            **({"breaker": summary.llm_breaker} if summary.llm_breaker else {}),
            **({"budget": ctx.llm_plan.summary()} if ctx.llm_plan is not None else {}),
        }
        records = next((m.records() for m in ctx.monitors().values()), [])
        if records:  # every request sent: what for, how it ended, its tokens and times
            llm["requests"] = [r.to_json() for r in records[:20000]]
        recordings = dict(outputs.recordings.recordings) if outputs.recordings else {}
        recordings.update(self.plan.recordings())
        models = list(dict.fromkeys([*ctx.models.describe_models(), *self.plan.models()]))
        return run_meta(
            root=self.root,
            out=self.run_dir,
            config=ctx.config.to_dict(),
            detectors=detectors,
            fused=s.fused,
            llm=llm,
            models=models + llm_models,
            recordings={n: recordings[n] for n in sorted(recordings)},
            logs={r.name: dict(r.meta) for r in done},
            summary=summary,
            executor=report.meta,
            incremental=self.plan.counters(),
            unscanned=unscanned,
        )


__all__ = [
    "EXECUTORS",
    "Executor",
    "LogOutcome",
    "LogResult",
    "LogStats",
    "NullProgress",
    "Progress",
    "Run",
    "ScanContext",
    "ScanJob",
    "ScanSummary",
    "ScoredFrame",
    "default_out",
    "get_executor",
    "log_id",
    "scan",
    "scan_log",
    "scan_one",
]


# what scans a log (numpy, the stages) is loaded on first use: not by a rescan that reuses every log
__getattr__ = lazy_getattr(
    __name__,
    globals(),
    {"scan_log": "logscan.pipeline.log_scan", "scan_one": "logscan.pipeline.log_scan"},
)
