"""Executors: where a scan's logs are computed. A registry, one contract.

An executor takes a :class:`ScanJob` (the context, the logs, the sinks) and
returns an :class:`ExecutorReport`: one :class:`~logscan.pipeline.records.LogOutcome`
per log it went through, in log order, with every sink told about each log
(``on_log_done``) in that order. ``local`` scans the logs one after another in
this process; ``ray`` (``logscan[ray]``) computes them on a Ray cluster and
streams the per-frame outputs here. ``EXECUTORS`` is a lazy
:class:`~logscan.registry.Registry` like the describers', backends' and detectors':
entries are named ``module:attribute`` and imported on first use, so the local
path never imports Ray or :mod:`logscan.distributed`. An executor declares its
``Options`` type and builds itself from the scan's settings (``from_config``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from logscan.pipeline.context import ScanContext, ScanSettings
from logscan.pipeline.records import LogOutcome
from logscan.registry import Registry
from logscan.sections import EXECUTORS as _EXECUTORS

if TYPE_CHECKING:
    from logscan.outputs.sinks import OutputSink


@dataclass(frozen=True)
class ScanJob:
    """What an executor runs: the scan's context, the logs (in order) and the sinks."""

    ctx: ScanContext
    root: Path
    paths: Sequence[Path]
    names: Sequence[str]
    sinks: Sequence[OutputSink] = ()
    #: The first interval id of the logs computed now (ids stay unique beside reused logs).
    first_interval_id: int = 0
    #: Called with each finished log after the sinks (``_Scan`` stores it as a per-log part).
    on_log_done: Callable[[LogOutcome], None] | None = None


@dataclass(frozen=True)
class ExecutorReport:
    """What an executor did: per log its outcome, plus run-level lines and ``run.json`` data."""

    outcomes: Sequence[LogOutcome]
    errors: Sequence[str] = ()
    warnings: Sequence[str] = ()
    #: ``run.json["executor"]`` (``None``: the local executor writes none).
    meta: Mapping[str, Any] | None = None
    #: ``Monitor.capabilities()`` of the LLM endpoint at the end, where an LLM judged.
    llm_mode: Mapping[str, Any] | None = field(default=None)


class Executor(Protocol):
    """Runs a :class:`ScanJob`; built by ``from_config`` from the scan's settings."""

    name: ClassVar[str]
    Options: ClassVar[type]

    @classmethod
    def from_config(cls, settings: ScanSettings) -> Executor: ...

    def run(self, job: ScanJob) -> ExecutorReport: ...


def breaker_lines(
    outcomes: Sequence[LogOutcome], total: int, keep_going: bool
) -> tuple[list[str], list[str], bool]:
    """(errors, warnings, stop) once a log tripped the LLM endpoint's circuit breaker."""
    tripped = next((o.stats.llm_breaker for o in outcomes if o.stats.llm_breaker), "")
    if not tripped:
        return [], [], False
    if keep_going:
        line = f"LLM not run on the remaining frames: {tripped} (finished with the other detectors)"
        return [], [line], False
    line = f"LLM endpoint unusable, scan stopped after {len(outcomes)} of {total} logs: {tripped}"
    return [line], [], True


def finish_log(sinks: Sequence[OutputSink], outcome: LogOutcome) -> None:
    """Tell every sink that a log is done (its results, or ``None`` when it failed)."""
    res = outcome.result
    for sink in sinks:
        if res is None:
            sink.on_log_done(outcome.name, None, ())
        else:
            sink.on_log_done(outcome.name, res.results, res.intervals)


def complete_log(job: ScanJob, outcome: LogOutcome) -> None:
    """A log is done: tell the sinks, then the job's ``on_log_done`` (which stores its part)."""
    finish_log(job.sinks, outcome)
    if job.on_log_done is not None:
        job.on_log_done(outcome)


@dataclass(frozen=True)
class LocalOptions:
    """The local executor has no options (the scan's settings say all it needs)."""


class LocalExecutor:
    """The logs one after another in this process (stops when the LLM endpoint fails for good)."""

    name: ClassVar[str] = "local"
    Options: ClassVar[type[LocalOptions]] = LocalOptions

    def __init__(self, options: LocalOptions | None = None) -> None:
        self.options = options or LocalOptions()

    @classmethod
    def from_config(cls, settings: ScanSettings) -> LocalExecutor:
        return cls(LocalOptions())

    def run(self, job: ScanJob) -> ExecutorReport:
        from logscan.pipeline import log_scan  # (numpy and the stages: loaded only to scan)

        ctx = job.ctx
        outcomes: list[LogOutcome] = []
        next_id = job.first_interval_id
        errors: list[str] = []
        warnings: list[str] = []
        for path, name in zip(job.paths, job.names, strict=True):
            outcome = log_scan.scan_one(ctx, path, name, job.sinks, first_interval_id=next_id)
            if outcome.result is not None:
                next_id += len(outcome.result.intervals)
            complete_log(job, outcome)
            outcomes.append(outcome)
            errors, warnings, stop = breaker_lines(
                outcomes, len(job.paths), ctx.settings.keep_going
            )
            if stop:
                break
        monitors = list(ctx.monitors().values())
        mode = monitors[0].capabilities() if monitors else None
        return ExecutorReport(outcomes, errors, warnings, None, mode)


#: Executor name -> class: the registry is declared in :mod:`logscan.sections` (the config
#: checks names against it without importing an executor).
EXECUTORS: Registry[type[Executor]] = _EXECUTORS


def get_executor(name: str, **options: Any) -> Executor:
    """The executor registered as ``name``, built with ``options`` (its constructor's keywords).

    An unknown name is a :class:`~logscan.errors.ConfigError` naming the registered ones.
    """
    executor: Executor = EXECUTORS[name](**options)
    return executor


def executor_from_config(settings: ScanSettings) -> Executor:
    """The executor ``scan.executor`` names, built by its class from the scan's settings."""
    return EXECUTORS[settings.executor].from_config(settings)


__all__ = [
    "EXECUTORS",
    "Executor",
    "ExecutorReport",
    "LocalExecutor",
    "LocalOptions",
    "ScanJob",
    "breaker_lines",
    "complete_log",
    "executor_from_config",
    "finish_log",
    "get_executor",
]
