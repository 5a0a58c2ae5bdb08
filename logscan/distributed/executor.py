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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from logscan.cache import Cache
from logscan.config import ScanConfig
from logscan.distributed import windows
from logscan.distributed.limiter import ActorLimiter, LeaseLimiter
from logscan.distributed.overlay import merge_shards
from logscan.distributed.worker import (
    CacheAccess,
    CacheServer,
    ComputeActor,
    TaskResult,
    TaskSpec,
    compute_log,
    node_id,
    pack_bundle,
)
from logscan.errors import ConfigError
from logscan.outputs.sinks import RecordingSink, ThumbnailSink
from logscan.pipeline.context import ScanContext, ScanSettings, shared_endpoint
from logscan.pipeline.executors import ExecutorReport, ScanJob, breaker_lines, complete_log
from logscan.pipeline.log_scan import profile_of_log, replay_log, scan_one
from logscan.pipeline.records import LogOutcome, LogStats
from logscan.pipeline.run import Progress, Run

log = logging.getLogger("logscan")


@dataclass(frozen=True)
class RayOptions:
    """How the scan uses Ray (the CLI sets ``address``; the rest is API-only)."""

    #: ``""`` starts a local cluster (or reuses ``ray.init`` done by the caller);
    #: ``"auto"`` joins the cluster of this node; ``"ray://host:10001"`` a remote one.
    address: str = ""
    #: CPUs a local cluster started here gets (``None`` = all).
    local_num_cpus: int | None = None
    num_cpus_per_task: float = 1.0
    #: GPUs (fractions allowed) each compute task reserves: image detectors, OWL-ViT.
    num_gpus_per_task: float = 0.0
    resources: Mapping[str, float] = field(default_factory=dict)
    #: Ray re-runs a task whose worker died this many times (restarts an actor as often).
    max_retries: int = 3
    #: ``0``: one Ray task per log. ``N > 0``: a pool of N long-lived compute actors, each
    #: holding the resources above (e.g. one GPU) and its loaded models for the whole scan.
    actors: int = 0
    #: How workers read the run's cache: the file (same machine), the cache-server
    #: actor (any machine), or ``auto`` (file on the driver's node, actor elsewhere).
    cache_access: CacheAccess = "auto"
    #: Global LLM request rate for the endpoint (``None`` = only the concurrency limit).
    llm_requests_per_s: float | None = None
    #: torch intra-op threads in each task (``None``: Ray's default, ``num_cpus_per_task``).
    #: Neural scores are bit-identical to a local scan only at the local thread count.
    threads_per_task: int | None = None
    #: A picklable Progress the workers report to (tests use it to inject faults).
    worker_progress: Progress | None = None
    #: Who writes a log's thumbnails and recording: ``workers`` (each task, into the run
    #: directory: it must be on a file system every node sees, like the logs), ``driver``
    #: (replays each log's frames after the compute phase), or ``auto``: the workers on a
    #: one-node cluster of this machine, else (several nodes, ``ray://``) the driver.
    outputs: Literal["auto", "workers", "driver"] = "auto"
    #: Logs longer than two windows of this many seconds of log time get one window task
    #: per window first (``distributed/windows.py``); ``0`` never splits.
    window_s: float = 300.0


# --------------------------------------------------------------------------- driver side
def _import_ray() -> Any:
    try:
        import ray
    except ImportError as err:
        raise ConfigError(
            "executor 'ray' needs Ray: pip install 'logscan[ray]' (ray is not installed)"
        ) from err
    return ray


def _ensure_ray(ray: Any, opts: RayOptions) -> bool:
    """Connect to (or start) a cluster; True when this call started it (and must stop it)."""
    if ray.is_initialized():
        return False
    try:
        if opts.address:
            ray.init(address=opts.address, include_dashboard=False)
        else:
            ray.init(num_cpus=opts.local_num_cpus, include_dashboard=False)
    except (ConnectionError, RuntimeError, ValueError) as err:
        where = opts.address or "a local cluster"
        raise ConfigError(f"ray address {where!r}: cannot connect: {err}") from err
    return True


class _Dispatch:
    """One Ray task per log, all submitted at once; Ray schedules them on free resources."""

    def __init__(self, ray: Any, opts: RayOptions) -> None:
        self.remote = ray.remote(compute_log).options(
            num_cpus=opts.num_cpus_per_task,
            num_gpus=opts.num_gpus_per_task,
            resources=dict(opts.resources) or None,
            max_retries=opts.max_retries,
            retry_exceptions=False,
        )

    def ready(self) -> bool:
        return True

    def submit(self, spec: TaskSpec, bundles_ref: Any) -> Any:
        return self.remote.remote(spec, bundles_ref)

    def done(self, ref: Any) -> None:
        """``ref`` finished (its result has not been fetched yet)."""

    def close(self) -> None:
        """Release what the dispatcher holds."""


class _ActorPool(_Dispatch):
    """N compute actors with resource requests; each takes the next log when it is free."""

    def __init__(self, ray: Any, opts: RayOptions) -> None:
        self.ray = ray
        cls = ray.remote(ComputeActor).options(
            num_cpus=opts.num_cpus_per_task,
            num_gpus=opts.num_gpus_per_task,
            resources=dict(opts.resources) or None,
            max_restarts=opts.max_retries,
            max_task_retries=opts.max_retries,
        )
        self.actors = [cls.remote() for _ in range(opts.actors)]
        self.free = list(self.actors)
        self.busy: dict[Any, Any] = {}

    def ready(self) -> bool:
        return bool(self.free)

    def submit(self, spec: TaskSpec, bundles_ref: Any) -> Any:
        actor = self.free.pop()
        ref = actor.compute.remote(spec, bundles_ref)
        self.busy[ref] = actor
        return ref

    def done(self, ref: Any) -> None:
        self.free.append(self.busy.pop(ref))

    def close(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors, self.free = [], []


class RayExecutor:
    """Compute the logs on a Ray cluster, assemble the run here."""

    name: ClassVar[str] = "ray"
    Options: ClassVar[type[RayOptions]] = RayOptions

    def __init__(self, options: RayOptions | None = None) -> None:
        self.ray = _import_ray()  # fail before the scan starts, naming the extra
        self.options = options

    @classmethod
    def from_config(cls, settings: ScanSettings) -> RayExecutor:
        """Ray with the cluster ``scan.ray_address`` names (the other options are API-only)."""
        return cls(RayOptions(address=settings.ray_address))

    def run(self, job: ScanJob) -> ExecutorReport:
        opts = self.options or RayOptions(address=job.ctx.settings.ray_address)
        started = _ensure_ray(self.ray, opts)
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
        dispatch: _Dispatch = _ActorPool(ray, opts) if opts.actors > 0 else _Dispatch(ray, opts)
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
        self, dispatch: _Dispatch, bundles_ref: Any, pending: dict[Any, str], specs: list[TaskSpec]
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
