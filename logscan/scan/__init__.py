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

from logscan.cache import Cache
from logscan.config import ScanConfig, load_config
from logscan.errors import ConfigError
from logscan.scan.context import ScanContext
from logscan.scan.executors import EXECUTORS, Executor, ExecutorReport, ScanJob, get_executor
from logscan.scan.log_scan import scan_log, scan_one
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
    from logscan.outputs.sinks import OutputSink, RecordingSink, ThumbnailSink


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
        from logscan.outputs.tables import intervals_frame, results_frame

        ctx, start = self.ctx, time.perf_counter()
        nominal = ctx.models.nominal_dir(self.root)
        paths = [p for p in find_logs(self.root) if not inside(p, nominal)]
        names = [log_id(p, self.root) for p in paths]
        self.run_dir.mkdir(parents=True, exist_ok=True)
        outputs = _outputs(ctx, self.run_dir)
        report = self.executor.run(ScanJob(ctx, self.root, paths, names, outputs.sinks))
        errors = list(report.errors)
        if not paths:  # never a silent success: nothing was scanned
            errors.append(f"{str(self.root)!r}: no log found to scan ({_formats()})")
        summary = ScanSummary.of(
            report.outcomes,
            logs=len(paths),
            errors=errors,
            warnings=report.warnings,
            notes=ctx.models.notes,
            wall_s=time.perf_counter() - start,
        )
        ctx.progress.stage("outputs")
        done = [o.result for o in report.outcomes if o.result is not None]
        results = [r for res in done for r in res.results]
        frames_df = results_frame(results)
        if len(frames_df):
            thumbs = outputs.thumbs
            frames_df["thumb"] = thumbs.column(results) if thumbs else [""] * len(results)
        intervals_df = intervals_frame([iv for res in done for iv in res.intervals])
        meta = self.meta(report, summary, done, outputs)
        for sink in outputs.sinks:
            sink.on_run_done(self.run_dir, frames_df, intervals_df, meta)
        return Run(self.run_dir, frames_df, intervals_df, meta)

    def meta(
        self,
        report: ExecutorReport,
        summary: ScanSummary,
        done: list[LogResult],
        outputs: _Outputs,
    ) -> dict[str, Any]:
        ctx, s = self.ctx, self.ctx.settings
        detectors: dict[str, Any] = {}
        for profile, bundle in ctx.models.loaded().items():
            if bundle is None:
                continue
            for d in s.detectors.get(profile, ()):
                if d in bundle.detectors:
                    det = bundle.detectors[d]
                    detectors.setdefault(d, {})[profile] = {
                        "threshold": threshold_of(det),
                        "kind": det.kind,
                        "fingerprint": bundle.fingerprint,
                    }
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
        recordings = outputs.recordings.recordings if outputs.recordings else {}
        return run_meta(
            root=self.root,
            out=self.run_dir,
            config=ctx.config.to_dict(),
            detectors=detectors,
            fused=s.fused,
            llm=llm,
            models=ctx.models.describe_models() + llm_models,
            recordings=recordings,
            logs={r.name: dict(r.meta) for r in done},
            summary=summary,
            executor=report.meta,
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
