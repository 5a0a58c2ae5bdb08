"""``logscan scan``: discover -> (executor: per log scan_log) -> sinks -> ``Run``.

:func:`scan` is the one function the CLI and the Python API both call. It
builds the :class:`~logscan.scan.context.ScanContext` from the config, finds
the logs (never the nominal set), picks the executor from ``EXECUTORS``, hands
it the output sinks, sums the logs' stats into the summary and lets the sinks
write the run. See docs/architecture.md, "Scan: stages, sinks, executors".
"""

from __future__ import annotations

import sys
import time
import types
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan._lazy import lazy_getattr
from logscan.cache import Cache
from logscan.config import ScanConfig, load_config
from logscan.errors import ConfigError
from logscan.scan.context import ScanContext
from logscan.scan.executors import EXECUTORS, Executor, ExecutorReport, ScanJob, get_executor
from logscan.scan.outcomes import not_scanned
from logscan.scan.records import LogOutcome, LogResult, LogStats, ScoredFrame
from logscan.scan.run import (
    NullProgress,
    Progress,
    Run,
    ScanSummary,
    default_out,
    inside,
    log_id,
    run_meta,
)
from logscan.scan.stages import threshold_of

if TYPE_CHECKING:
    import pandas as pd

    from logscan.outputs.sinks import OutputSink, RecordingSink, ThumbnailSink
    from logscan.scan.incremental import PartStore, Plan
    from logscan.scan.log_scan import scan_log, scan_one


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


def _outputs(ctx: ScanContext, run_dir: Path) -> _Outputs:
    from logscan.outputs.sinks import RecordingSink, ReportSink, TablesSink, ThumbnailSink

    s = ctx.settings
    thumbs = ThumbnailSink(run_dir) if s.thumbnails else None
    recordings = RecordingSink(run_dir) if s.recordings else None
    sinks: list[OutputSink] = [x for x in (thumbs, recordings) if x is not None]
    sinks.append(TablesSink())
    if s.report:
        sinks.append(ReportSink())
    return _Outputs(sinks, thumbs, recordings)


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
) -> Run:
    """Scan ``path`` (a log directory or one log) and return the :class:`Run`.

    ``config`` is a :class:`ScanConfig`, a path to ``logscan.toml``, or a mapping of
    dotted overrides (``{"llm.backend": "none", "scan.rate_hz": 2.0}``). ``executor``
    overrides ``scan.executor`` (e.g. a ``RayExecutor`` with its options).
    """
    root = Path(path)
    if not root.exists():
        raise ConfigError(f"{str(root)!r}: no such file or directory")
    cfg = _config(config)
    run_dir = Path(out) if out else default_out(root)
    ctx = ScanContext.from_config(cfg, cache=cache, progress=progress)
    runner = executor if executor is not None else get_executor(ctx.settings.executor)
    return _Scan(ctx, root, run_dir, runner).run()


class _Scan:
    def __init__(self, ctx: ScanContext, root: Path, run_dir: Path, executor: Executor) -> None:
        self.ctx, self.root, self.run_dir, self.executor = ctx, root, run_dir, executor

    def run(self) -> Run:
        from logscan.logs import find_logs
        from logscan.outputs._names import report_pages
        from logscan.scan import uptodate
        from logscan.scan.incremental import PartStore, settings_key

        ctx, start = self.ctx, time.perf_counter()
        nominal = ctx.models.nominal_dir(self.root)
        paths = [p for p in find_logs(self.root) if not inside(p, nominal)]
        names = [log_id(p, self.root) for p in paths]
        self.run_dir.mkdir(parents=True, exist_ok=True)
        outputs = _outputs(ctx, self.run_dir)
        parts = PartStore(
            self.run_dir,
            settings_key(ctx, nominal),
            thumbs=outputs.thumbs,
            recordings=outputs.recordings is not None,
        )
        self.plan = plan = parts.plan(paths, names)  # unchanged logs are not opened
        job = ScanJob(
            ctx,
            self.root,
            plan.scan_paths,
            plan.scan_names,
            outputs.sinks,
            first_interval_id=plan.next_interval_id(),
            on_log_done=lambda o: self._store(parts, outputs, o),
        )
        ctx.progress.logs_planned(len(plan.scan_paths), len(plan.reused) + len(plan.skipped))
        # nothing to scan: no executor starts (a Ray cluster, an LLM endpoint's probe)
        report = self.executor.run(job) if plan.scan_paths else ExecutorReport([])
        parts.remove(plan.removed)
        fresh = {o.name: o for o in report.outcomes}
        kept: dict[str, LogOutcome] = {n: st.outcome() for n, st in plan.reused.items()}
        kept.update(plan.skipped)
        outcomes = [kept[n] if n in kept else fresh[n] for n in names if n in kept or n in fresh]
        errors = list(report.errors)
        if not paths:  # never a silent success: nothing was scanned
            errors.append(f"{str(self.root)!r}: no log found to scan ({_formats()})")
        summary = ScanSummary.of(
            outcomes,
            logs=len(paths),
            errors=errors,
            warnings=report.warnings,
            notes=[*ctx.models.notes, *plan.notes],
            wall_s=time.perf_counter() - start,
        )
        summary.logs_reused = len(plan.reused)
        summary.logs_rescanned = len(fresh)
        summary.logs_removed = len(plan.removed)
        ctx.progress.stage("outputs")
        done = [o.result for o in outcomes if o.result is not None]
        digests = [(res.name, parts.digest(res.name)) for res in done]
        stored = [(n, d) for n, d in digests if d is not None]
        unscanned = not_scanned(outcomes, dict(zip(names, paths, strict=True)))
        meta = self.meta(report, summary, done, outputs, unscanned)
        key = None
        skipped = [o for o in outcomes if o.state == "skipped"]
        if paths and len(stored) == len(done) and len(done) + len(skipped) == len(paths):
            key = uptodate.run_key(self.run_dir, parts.key, stored, meta)
        scanned_names = [res.name for res in done]
        pages = report_pages(scanned_names) if ctx.settings.report else []
        unchanged = len(plan.reused) + len(plan.skipped) == len(paths)
        if key is not None and unchanged and uptodate.is_current(self.run_dir, key, pages):
            meta["incremental"]["outputs_kept"] = True  # (not a key input: scan activity)
            uptodate.restamp(self.run_dir, key, pages, meta)
            return Run(self.run_dir, meta=meta)  # the tables are read if asked for
        meta["incremental"]["outputs_kept"] = False
        uptodate.invalidate(self.run_dir)
        frames_df, intervals_df = self._tables(parts, plan, outputs, done, stored)
        for sink in outputs.sinks:
            sink.on_run_done(self.run_dir, frames_df, intervals_df, meta)
        if key:
            uptodate.commit(self.run_dir, key, pages)
        frames_df.attrs.clear()  # written with the table; pandas would copy it into every column
        return Run(self.run_dir, frames_df, intervals_df, meta)

    def _tables(
        self,
        parts: PartStore,
        plan: Plan,
        outputs: _Outputs,
        done: list[LogResult],
        stored: list[tuple[str, str]],
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The run's results and intervals tables, joined from the logs' parts."""
        from logscan.outputs.part_tables import (
            PARTS_ATTR,
            concat_results,
            log_table,
            reusable_run_table,
        )
        from logscan.outputs.tables import intervals_frame

        frames_df = None
        if len(stored) == len(done) and all(res.name in plan.reused for res in done):
            frames_df = reusable_run_table(self.run_dir, stored)  # nothing changed
        if frames_df is None:
            tables = []  # per log, in the tree's order: a reused log's stored rows as they are
            for res in done:
                if res.name in plan.reused:
                    tables.append(plan.reused[res.name].table())
                    continue
                table = parts.take_table(res.name)  # as its part was written, if it was
                if table is None:
                    table = log_table(res.results, outputs.thumbs)
                if "thumb" not in table.columns:
                    table["thumb"] = [""] * len(table)
                tables.append(table)
            frames_df = concat_results(tables)
            if not len(frames_df) and "thumb" in frames_df.columns:
                frames_df = frames_df.drop(columns=["thumb"])
        frames_df.attrs.clear()
        if len(stored) == len(done):  # the next scan takes this table as it is, if no part changes
            frames_df.attrs[PARTS_ATTR] = [list(p) for p in stored]
        intervals_df = intervals_frame([iv for res in done for iv in res.intervals])
        return frames_df, intervals_df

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

    def _store(self, parts: Any, outputs: _Outputs, outcome: LogOutcome) -> None:
        """Keep a finished log as a per-log part of the run (what a rescan reuses)."""
        res = outcome.result
        if res is None:
            if outcome.state == "skipped":  # an unchanged skipped log is not opened again
                parts.save(outcome, detectors={}, models=(), recording=None)
            return
        recording = outputs.recordings.recordings.get(outcome.name) if outputs.recordings else None
        parts.save(
            outcome,
            detectors={res.profile: self._detectors(res.profile)},
            models=self.ctx.models.describe_models(),
            recording=recording,
        )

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
        }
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
    {"scan_log": "logscan.scan.log_scan", "scan_one": "logscan.scan.log_scan"},
)


class _ScanModule(types.ModuleType):
    """``logscan.scan`` is this package *and* the API function: ``logscan.scan(path, ...)``.

    Importing the subpackage binds ``logscan.scan`` to the module (Python's import
    system does that), so the module itself is made callable, forwarding to :func:`scan`.
    """

    def __call__(
        self,
        path: Path | str,
        config: ScanConfig | Path | str | Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> Run:
        return scan(path, config, **kwargs)


sys.modules[__name__].__class__ = _ScanModule
