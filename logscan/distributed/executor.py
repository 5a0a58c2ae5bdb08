"""``logscan scan --executor ray``: compute on a Ray cluster, assemble on the driver.

The ``ray`` entry of :data:`~logscan.pipeline.executors.EXECUTORS`. Phase 1
(compute) fans out one Ray task per log (or feeds a pool of compute actors). A
task runs the same :func:`~logscan.pipeline.log_scan.scan_one` as a local scan,
with no sinks, over an :class:`~logscan.distributed.overlay.OverlayCache`
(reads fall through to the run's cache, writes stay in the task), and returns
the log's outcome — results, intervals and :class:`~logscan.pipeline.records.LogStats`,
every LLM counter included — with its new cache entries. The driver merges each
shard into the run's cache as it arrives (a killed driver resumes from it).

A task also writes the log's per-frame outputs (thumbnails and its rerun
recording, which depend on that log alone: a recording names intervals by their
stable ``iv-`` key, not by run-wide number) straight into the run directory, when
every node sees it (``RayOptions.outputs``: a one-node cluster by default).

Phase 2 (assemble) walks the logs in order on the driver: the task's outcome is
the log's (interval ids shifted to run-wide ones) and the outputs it wrote are
listed; the driver reads no frame. Where the tasks could not write the outputs
(``outputs = "driver"``), they are streamed to the sinks by replaying the log's
frames and cached descriptions. A log whose Ray task did not finish (retries
exhausted) is scanned here instead. The run's summary is the sum of the logs'
stats, exactly as in a local scan.

Ray is imported only inside functions. The worker side lives in ``worker.py``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from logscan.cache import Cache
from logscan.config import ScanConfig
from logscan.distributed import windows
from logscan.distributed.cluster import ActorPool, RayOptions, TaskDispatch, ensure_ray, import_ray
from logscan.distributed.limiter import ActorLimiter, LeaseLimiter
from logscan.distributed.overlay import merge_shards
from logscan.distributed.replay import profile_of_log, replay_log
from logscan.distributed.worker import (
    CacheServer,
    TaskResult,
    TaskSpec,
    node_id,
    pack_bundle,
)
from logscan.outputs.sinks import RecordingSink, ThumbnailSink
from logscan.pipeline.context import ScanContext, ScanSettings, shared_endpoint
from logscan.pipeline.executors import ExecutorReport, ScanJob, breaker_lines, complete_log
from logscan.pipeline.log_scan import scan_one
from logscan.pipeline.records import LogOutcome, LogStats
from logscan.pipeline.run import Progress, Run

log = logging.getLogger("logscan")


class RayExecutor:
    """Compute the logs on a Ray cluster, assemble the run here."""

    name: ClassVar[str] = "ray"
    Options: ClassVar[type[RayOptions]] = RayOptions

    def __init__(self, options: RayOptions | None = None) -> None:
        self.ray = import_ray()  # fail before the scan starts, naming the extra
        self.options = options

    @classmethod
    def from_config(cls, settings: ScanSettings) -> RayExecutor:
        """Ray with the cluster ``scan.ray_address`` names (the other options are API-only)."""
        return cls(RayOptions(address=settings.ray_address))

    def run(self, job: ScanJob) -> ExecutorReport:
        opts = self.options or RayOptions(address=job.ctx.settings.ray_address)
        started = ensure_ray(self.ray, opts)
        try:
            return _RayScan(self.ray, job, opts).run()
        finally:
            if started:
                self.ray.shutdown()


def run_ray(
    cfg: ScanConfig,
    root: Path | str,
    out: Path | str,
    *,
    progress: Progress | None = None,
    cache: Cache | None = None,
    options: RayOptions | None = None,
) -> Run:
    """``logscan.scan(root, cfg, out=out)`` on Ray: the same outputs as the local executor."""
    from logscan.pipeline import scan

    return scan(root, cfg, out=out, progress=progress, cache=cache, executor=RayExecutor(options))


def _profiles(ctx: ScanContext, paths: Sequence[Path]) -> list[str]:
    """The profiles of the logs (their detector bundles are fitted once, here, and shipped)."""
    found = {p for p in (profile_of_log(ctx, path) for path in paths) if p is not None}
    return sorted(found)


def _task_path(path: Path) -> str:
    """The log's path for a worker: as given when absolute (error lines read as locally)."""
    return str(path if path.is_absolute() else path.resolve())


@dataclass
class _Phase1:
    """What the compute phase did."""

    results: dict[str, TaskResult] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    workers: dict[str, int] = field(default_factory=dict)
    shard_entries: int = 0


class _RayScan:
    """One distributed scan: fit on the driver, fan out, merge, assemble."""

    def __init__(self, ray: Any, job: ScanJob, opts: RayOptions) -> None:
        self.ray, self.job, self.opts = ray, job, opts
        self.ctx = job.ctx
        self.progress = job.ctx.progress
        self.thumbs: ThumbnailSink | None = None
        self.recs: RecordingSink | None = None
        self.on_workers = False
        self.replayed = 0  # logs whose frames the driver read again to write their outputs

    def _actor(self, cls: type, *args: Any, **options: Any) -> Any:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        strategy = NodeAffinitySchedulingStrategy(node_id=node_id(), soft=False)
        return (
            self.ray.remote(cls)
            .options(num_cpus=0, scheduling_strategy=strategy, **options)
            .remote(*args)
        )

    def run(self) -> ExecutorReport:
        ray, ctx, opts, job = self.ray, self.ctx, self.opts, self.job
        start = time.perf_counter()
        bundles = {p: pack_bundle(ctx.bundle(p)) for p in _profiles(ctx, job.paths)}
        bundles_ref = ray.put(bundles)
        fit_s = time.perf_counter() - start
        main = ctx.cache
        nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        use_server = opts.cache_access == "actor" or (
            opts.cache_access == "auto" and (main.path is None or nodes > 1)
        )
        server = self._actor(CacheServer, main, max_concurrency=8) if use_server else None
        self.thumbs = next((x for x in job.sinks if isinstance(x, ThumbnailSink)), None)
        self.recs = next((x for x in job.sinks if isinstance(x, RecordingSink)), None)
        # auto: only where the one node is this machine (not a remote ray:// cluster)
        here = nodes == 1 and not opts.address.startswith("ray://")
        self.on_workers = (self.thumbs or self.recs) is not None and (
            opts.outputs == "workers" or (opts.outputs == "auto" and here)
        )
        limiter = None
        if shared_endpoint(ctx.config):  # a shared endpoint; an embedded model is per worker
            llm = ctx.config.llm
            lease_s = llm.timeout_s * (llm.max_retries + 1) + 60.0
            limiter = self._actor(
                LeaseLimiter,
                llm.concurrency,
                opts.llm_requests_per_s,
                lease_s,
                max_concurrency=10_000,
            )
            # a log computed here (its task failed) goes through the same global limit
            self.ctx = dataclasses.replace(ctx, limiter=ActorLimiter(limiter))
        dispatch: TaskDispatch = (
            ActorPool(ray, opts) if opts.actors > 0 else TaskDispatch(ray, opts)
        )
        pending: dict[Any, str] = {}
        planned = windows.plan(job.paths, job.names, opts.window_s, ctx.settings.time_source)
        try:
            try:
                spec = functools.partial(self._spec, server, limiter)
                split = self._fan_out(dispatch, bundles_ref, pending, [spec(*w) for w in planned])
                logs = [spec(p, n) for p, n in zip(job.paths, job.names, strict=True)]
                phase1 = self._fan_out(dispatch, bundles_ref, pending, logs)
            finally:
                for ref in pending:  # interrupted: leave no task running for nobody
                    with contextlib.suppress(Exception):
                        ray.cancel(ref)
                dispatch.close()
            limiter_stats = ray.get(limiter.stats.remote()) if limiter is not None else None
            compute_s = time.perf_counter() - start
            outcomes, assembled = self._assemble(phase1)
        finally:
            for handle in (server, limiter):
                if handle is not None:
                    ray.kill(handle)
        computed = sum((r.outcome.stats for r in phase1.results.values()), LogStats()).counters()
        errors, warnings, _ = breaker_lines(outcomes, len(job.paths), ctx.settings.keep_going)
        warnings += [
            f"{name}: Ray task failed ({err}); computed on the driver"
            for name, err in phase1.failed.items()
        ]
        meta = {
            "kind": "ray",
            "address": opts.address or "local",
            "nodes": nodes,
            "tasks": len(job.paths),
            "compute_s": round(compute_s, 3),
            "fit_s": round(fit_s, 3),
            "task_s": {n: round(r.seconds, 3) for n, r in phase1.results.items()},
            "task_errors": {
                n: r.outcome.error for n, r in phase1.results.items() if r.outcome.error
            },
            "cache_access": "actor" if server is not None else "file",
            "workers": dict(phase1.workers),
            "compute": {**computed, "shard_entries": phase1.shard_entries},
            "assemble": assembled.counters(),
            "outputs": "workers" if self.on_workers else "driver",
            "replayed_logs": self.replayed,
            "failed_tasks": dict(phase1.failed),
            "llm_limiter": limiter_stats,
            "windows": windows.work_summary(
                planned, (r.outcome.stats for r in split.results.values()), split.failed
            ),
        }
        return ExecutorReport(outcomes, errors, warnings, meta)

    def _assemble(self, phase1: _Phase1) -> tuple[list[LogOutcome], LogStats]:
        """The logs in order: each task's outcome (ids shifted), frames replayed to the sinks."""
        job, ctx = self.job, self.ctx
        outcomes: list[LogOutcome] = []
        assembled = LogStats()
        next_id = job.first_interval_id
        for path, name in zip(job.paths, job.names, strict=True):
            task = phase1.results.get(name)
            if task is None:  # Ray gave up on the task: compute the log here
                outcome = scan_one(ctx, path, name, job.sinks, first_interval_id=next_id)
                assembled = assembled + outcome.stats
            else:
                outcome = task.outcome
                if task.outputs is not None:  # the task wrote them: list them, nothing per frame
                    if self.thumbs is not None:
                        self.thumbs.adopt(name, task.outputs.thumbs)
                    if self.recs is not None:
                        self.recs.adopt(name, task.outputs.recording)
                if outcome.result is not None:
                    outcome = dataclasses.replace(outcome, result=outcome.result.shifted(next_id))
                    if job.sinks and task.outputs is None:
                        replay_log(ctx, path, name, job.sinks)
                        self.replayed += 1
            if outcome.result is not None:
                next_id += len(outcome.result.intervals)
            complete_log(job, outcome)
            outcomes.append(outcome)
        return outcomes, assembled

    def _run_dir(self) -> str | None:
        """Where the tasks write the per-log outputs (``None``: the driver writes them)."""
        if not self.on_workers:
            return None
        sink = self.thumbs if self.thumbs is not None else self.recs
        assert sink is not None
        return str(sink.run_dir.resolve())

    def _spec(
        self, server: Any, limiter: Any, path: Path, name: str, window: Any = None
    ) -> TaskSpec:
        """The task of one log (or of one time window of it: no outputs)."""
        main, opts = self.ctx.cache, self.opts
        return TaskSpec(
            cfg=self.ctx.config,
            root=str(self.job.root.resolve()),
            path=_task_path(path),
            name=name,
            cache_path=str(main.path.resolve()) if main.path is not None else None,
            cache_access=opts.cache_access,
            driver_node=node_id(),
            cache_server=server,
            limiter=limiter,
            progress=opts.worker_progress,
            threads=opts.threads_per_task,
            run_dir=self._run_dir() if window is None else None,
            thumbnails=self.on_workers and self.thumbs is not None and window is None,
            recordings=self.on_workers and self.recs is not None and window is None,
            window=window,
        )

    def _fan_out(
        self,
        dispatch: TaskDispatch,
        bundles_ref: Any,
        pending: dict[Any, str],
        specs: list[TaskSpec],
    ) -> _Phase1:
        """Submit the tasks; merge each shard into the run's cache as it arrives."""
        ray = self.ray
        main = self.ctx.cache
        nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        queue: deque[TaskSpec] = deque(specs)
        what = "windows of long logs" if specs and specs[0].window is not None else "logs"
        label = f"ray: {len(specs)} {what} on {nodes} node(s)"
        if not specs:
            return _Phase1()
        self.progress.log_started(label, len(specs))
        out = _Phase1()
        while queue or pending:
            while queue and dispatch.ready():
                spec = queue.popleft()
                at = "" if spec.window is None else f" @ {spec.window[0]}"
                pending[dispatch.submit(spec, bundles_ref)] = spec.name + at
            done, _ = ray.wait(list(pending), num_returns=1)
            name = pending.pop(done[0])
            dispatch.done(done[0])
            try:
                res: TaskResult = ray.get(done[0])
            except ray.exceptions.RayError as err:
                out.failed[name] = type(err).__name__
                log.warning("ray task for %s failed after retries (%s); computed later", name, err)
                self.progress.frames_done(1)
                continue
            merge_shards(main, [res.entries])  # merged as it arrives: a killed driver resumes
            out.shard_entries += len(res.entries)
            out.results[name] = res
            key = f"{res.node[:8]}:{res.pid}"
            out.workers[key] = out.workers.get(key, 0) + 1
            self.progress.frames_done(1)
        self.progress.log_finished(label, None)
        return out


__all__ = ["RayExecutor", "RayOptions", "run_ray"]
