"""A scan's run: ``Run`` (the tables it wrote), ``ScanSummary``, the ``Progress`` protocol, ``run.json``.

``Run.load`` is the one reader of a run directory; ``ScanSummary.of`` sums the
logs' :class:`~logscan.pipeline.records.LogStats` into the run's totals; ``run_meta``
assembles ``run.json``.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from logscan import __version__
from logscan.errors import LogscanError
from logscan.pipeline.records import LogOutcome, LogStats

if TYPE_CHECKING:
    import pandas as pd


class Progress(Protocol):
    """What a scan reports while it runs; the CLI renders it (subclass it to pick hooks)."""

    def log_started(self, name: str, frames_expected: int) -> None:
        return None

    def stage(self, name: str, total: int | None = None) -> None:
        return None

    def frames_done(self, n: int) -> None:
        return None

    def log_finished(self, name: str, error: str | None) -> None:
        return None

    def log_skipped(self, name: str, reason: str) -> None:
        """A log ended without a scan for a stated reason (no camera, empty): not a failure."""
        return None

    def logs_planned(self, total: int, reused: int) -> None:
        """Before the first log: how many logs the scan goes through, and how many it reuses."""
        return None


class NullProgress(Progress):
    """Reports nothing."""


@contextlib.contextmanager
def verdict_progress(monitor: Any, progress: Progress) -> Iterator[list[int]]:
    """The LLM stage's bar moves with each verdict ``monitor`` gives (its ``on_verdict``),
    not per batch: a one-slot server answers a batch of 64 in minutes. Yields the number
    of verdicts so far (one list item), for a caller that counts the rest itself."""
    judged = [0]

    def tick() -> None:
        judged[0] += 1
        progress.frames_done(1)

    monitor.on_verdict = tick
    try:
        yield judged
    finally:
        monitor.on_verdict = None


@dataclass
class MonitorWork:
    """What a monitor did over a stretch of a scan (:func:`monitor_work`): the increase of
    each of its named counters (as ``llm_<name>``), the requests it sent and the warnings
    it added."""

    counters: dict[str, int] = field(default_factory=dict)
    records: list[Any] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


@contextlib.contextmanager
def monitor_work(monitor: Any, counters: Sequence[str]) -> Iterator[MonitorWork]:
    """Measure ``monitor``'s work inside the block: filled in when the block ends, also
    when it ends by an exception."""
    import dataclasses

    before = dataclasses.asdict(monitor.stats)
    start, warned = len(monitor.records()), len(monitor.warnings)
    work = MonitorWork()
    try:
        yield work
    finally:
        after = dataclasses.asdict(monitor.stats)
        work.counters = {f"llm_{k}": int(after[k]) - int(before[k]) for k in counters}
        work.records = monitor.records()[start:]
        work.warnings = monitor.warnings[warned:]


def log_id(path: Path, root: Path) -> str:
    """A log's name in results: its path relative to the scanned root (POSIX)."""
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        return path.name
    return rel.as_posix() if str(rel) != "." else path.name


def inside(path: Path, parent: Path | None) -> bool:
    """Whether ``path`` lies under ``parent`` (the nominal set is never scanned itself)."""
    if parent is None:
        return False
    try:
        path.resolve().relative_to(parent.resolve())
    except ValueError:
        return False
    return True


def default_out(root: Path) -> Path:
    """``reports/<name of the scanned directory>`` (a readable folder name, not a slug)."""
    name = Path(root).resolve().name.strip("/")
    return Path("reports") / (
        "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "log"
    )


@dataclass
class ScanSummary:
    """The run's totals (``run.json["summary"]``, ``logscan scan --json``).

    What the run says of its logs (found, scanned, skipped, failed; reused), the
    logs' :class:`~logscan.pipeline.records.LogStats` summed (``totals``: every counter is
    declared there, once) and the run-level lines. :meth:`as_dict` lays them out.
    """

    #: The counters of ``totals`` (and its breaker line) in the order ``run.json["summary"]``
    #: has always listed them, between the log counts and ``logs_reused``.
    TOTALS: ClassVar[tuple[str, ...]] = (
        "frames",
        "frames_flagged",
        "intervals",
        "detector_computations",
        "detector_cache_hits",
        "describe_computations",
        "llm_requests",
        "llm_retried",
        "llm_failed",
        "llm_skipped_by_breaker",
        "llm_cache_hits",
        "llm_skipped_by_cascade",
        "llm_skipped_unobserved",
        "llm_undetermined",
        "llm_not_asked_budget",
        "llm_prompt_tokens",
        "llm_completion_tokens",
        "llm_cached_prompt_tokens",
        "llm_request_ms",
        "llm_ttft_ms",
        "llm_server_ms",
        "llm_abandoned",
        "llm_breaker",
        "corrupt_frames",
        "frames_described",
        "frames_empty",
        "frames_unmatched",
        "frames_no_source",
        "frames_unobserved",
        "logs_images_only",
    )

    #: Every log found; each ends scanned, skipped (a stated reason, not a failure) or failed.
    logs: int = 0
    logs_scanned: int = 0
    logs_skipped: int = 0
    logs_failed: int = 0
    #: Skipped logs per reason (``no camera topic``, ``empty log``, ``no selected camera``).
    logs_skipped_by_reason: dict[str, int] = field(default_factory=dict)
    #: What scanning the logs did, summed over them.
    totals: LogStats = field(default_factory=LogStats)
    #: Incremental scanning: logs reused from the run's parts, scanned now, and gone.
    logs_reused: int = 0
    logs_rescanned: int = 0
    logs_removed: int = 0
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    @classmethod
    def of(
        cls,
        outcomes: Sequence[LogOutcome],
        *,
        logs: int,
        errors: Sequence[str] = (),
        warnings: Sequence[str] = (),
        notes: Sequence[str] = (),
        wall_s: float = 0.0,
    ) -> ScanSummary:
        """Sum the outcomes' stats; ``errors``/``warnings``/``notes`` are run-level lines."""
        total = sum((o.stats for o in outcomes), LogStats())
        by_reason: dict[str, int] = {}
        for o in outcomes:
            if o.skip_kind is not None:
                by_reason[o.skip_kind] = by_reason.get(o.skip_kind, 0) + 1
        return cls(
            logs=logs,
            logs_scanned=sum(o.state == "scanned" for o in outcomes),
            logs_skipped=sum(o.state == "skipped" for o in outcomes),
            logs_failed=sum(o.state == "failed" for o in outcomes),
            logs_skipped_by_reason=dict(sorted(by_reason.items())),
            totals=total,
            errors=[f"{o.name}: {o.error}" for o in outcomes if o.error] + list(errors),
            warnings=_unique([*total.warnings, *warnings]),
            notes=[*total.notes, *notes],
            wall_s=round(wall_s, 3),
        )

    @property
    def llm_breaker(self) -> str:
        """``<endpoint>: <cause>`` once the LLM endpoint's circuit breaker opened, else ``""``."""
        return self.totals.llm_breaker

    def as_dict(self) -> dict[str, Any]:
        """``run.json["summary"]``: the log counts, the totals' counters, the run-level lines."""
        totals: dict[str, Any] = {**self.totals.counters(), "llm_breaker": self.llm_breaker}
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "totals":
                out.update((k, totals[k]) for k in self.TOTALS)
            else:
                out[f.name] = getattr(self, f.name)
        return out


def _unique(lines: Sequence[str]) -> list[str]:
    return list(dict.fromkeys(lines))


class Run:
    """A finished scan: the same tables the CLI writes, as pandas DataFrames.

    A table not handed over is read from the run directory on first use (a rescan of
    an unchanged tree keeps the run's tables as they are and reads none of them).
    """

    def __init__(
        self,
        dir: Path,
        frames: pd.DataFrame | None = None,
        intervals: pd.DataFrame | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.dir = Path(dir)
        self._frames = frames
        self._intervals = intervals
        self.meta: dict[str, Any] = dict(meta or {})

    @property
    def frames(self) -> pd.DataFrame:
        if self._frames is None:
            self._frames = _read_table(self.dir / "results.parquet", required=True)
        return self._frames

    @property
    def intervals(self) -> pd.DataFrame:
        if self._intervals is None:
            self._intervals = _read_table(self.dir / "intervals.parquet", required=False)
        return self._intervals

    @property
    def summary(self) -> dict[str, Any]:
        return dict(self.meta.get("summary", {}))

    def __repr__(self) -> str:
        return f"Run({str(self.dir)!r}, logs={self.summary.get('logs')})"

    @classmethod
    def load(cls, run_dir: Path | str) -> Run:
        """Read a run directory back; a clear error where it is not one or is unreadable."""
        run_dir = Path(run_dir)
        meta_path = run_dir / "run.json"
        if not meta_path.is_file():
            raise LogscanError(f"{str(run_dir)!r}: not a logscan run directory (no run.json)")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise LogscanError(f"{str(meta_path)!r}: cannot read run metadata: {err}") from err
        frames = _read_table(run_dir / "results.parquet", required=True)
        intervals = _read_table(run_dir / "intervals.parquet", required=False)
        return cls(run_dir, frames, intervals, meta)


def _read_table(path: Path, *, required: bool) -> pd.DataFrame:
    import pandas as pd

    if not path.is_file():
        if required:
            raise LogscanError(
                f"{str(path.parent)!r}: not a logscan run directory (no {path.name})"
            )
        return pd.DataFrame()
    try:
        table = pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise LogscanError(f"{str(path)!r}: cannot read results: {err}") from err
    table.attrs.clear()  # the parts a scan joined it from: copied by pandas into every column
    return table


LLM_NOTES = {
    "none": (
        "No LLM judged this scan (llm.backend = 'none', the default): the flags come from "
        "the fast detectors alone. Add the embedded SmolLM2-135M with --llm local, or a "
        "capable model with --llm URL."
    ),
    "embedded": (
        "Judged by a small embedded model (SmolLM2-135M by default): it often gives the same "
        "label to normal and anomalous scenes; treat its verdicts as weak evidence and point "
        "llm.base_url at a capable OpenAI-compatible server for the paper's results."
    ),
}


def run_meta(
    *,
    root: Path,
    out: Path,
    config: Mapping[str, Any],
    detectors: Mapping[str, Any],
    fused: Mapping[str, Sequence[str]],
    llm: Mapping[str, Any],
    models: Sequence[str],
    recordings: Mapping[str, str],
    logs: Mapping[str, Any],
    summary: ScanSummary,
    executor: Mapping[str, Any] | None = None,
    incremental: Mapping[str, Any] | None = None,
    unscanned: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """``run.json``: what was scanned, how, with which models, and the summary."""
    meta: dict[str, Any] = {
        "logscan_version": __version__,
        "root": str(root.resolve()),
        "out": str(out.resolve()),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "config": dict(config),
        "detectors": dict(detectors),
        "fused": {p: list(v) for p, v in fused.items()},
        "llm": dict(llm),
        "llm_note": LLM_NOTES.get(str(llm.get("kind")), ""),
        "models": list(models),
        "rrd": dict(recordings),
        "logs": dict(logs),
        "not_scanned": [dict(r) for r in unscanned],
        "summary": summary.as_dict(),
    }
    if executor is not None:
        meta["executor"] = dict(executor)
    if incremental is not None:
        meta["incremental"] = dict(incremental)
    return meta


__all__ = [
    "LLM_NOTES",
    "MonitorWork",
    "NullProgress",
    "Progress",
    "Run",
    "ScanSummary",
    "default_out",
    "inside",
    "log_id",
    "monitor_work",
    "run_meta",
    "verdict_progress",
]
