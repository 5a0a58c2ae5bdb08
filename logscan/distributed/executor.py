"""``logscan scan --executor ray``: compute on a Ray cluster, assemble on the driver.

Phase 1 (compute) fans out one Ray task per log. A task builds an ordinary
:class:`~logscan.pipeline.Scanner` with recordings, thumbnails and the report
off, over an :class:`~logscan.distributed.overlay.OverlayCache` (reads fall
through to the run's cache, writes stay in the task), runs
``Scanner.scan_log`` (describe, detectors, LLM) and returns the new cache
entries. The driver merges each shard into the run's cache as it arrives.

Phase 2 (assemble) is the local scanner on the driver over the now-warm cache:
every stage is a cache hit, so ``results.parquet``, ``intervals.parquet``,
recordings and report are the local executor's by construction. A task that
Ray could not finish (retries exhausted) is simply computed here instead.

Ray is imported only inside functions. The worker side lives in ``worker.py``.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from logscan.cache import Cache
from logscan.config import ScanConfig
from logscan.distributed.limiter import ActorLimiter, LeaseLimiter
from logscan.distributed.overlay import (
    merge_shards,
)
from logscan.distributed.worker import (
    COUNTERS,
    CacheAccess,
    CacheServer,
    ComputeActor,
    LimitedScanner,
    TaskResult,
    TaskSpec,
    compute_log,
    node_id,
    pack_bundle,
)
from logscan.errors import ConfigError, LogscanError
from logscan.llm.registry import backend_class
from logscan.models import profile_of
from logscan.pipeline import FrameRow, Progress, Run, _inside, log_id
from logscan.records import FrameResult, Verdict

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


@dataclass
class Phase1:
    """What the compute phase did, for the run's summary and ``run.json``."""

    address: str
    nodes: int
    tasks: int
    seconds: float
    counters: dict[str, int]
    failed: dict[str, str]
    errors: dict[str, str]
    workers: dict[str, int]
    cache_access: str
    fit_s: float = 0.0
    task_s: dict[str, float] = field(default_factory=dict)
    limiter: dict[str, Any] | None = None


class _AssembleScanner(LimitedScanner):
    """Phase 2 on the driver: the local scan over the warm cache, plus provenance."""

    phase1: Phase1 | None = None
    llm_cached: dict[str, dict[tuple[str, int], bool]]

    def fuse(
        self,
        name: str,
        profile: str,
        bundle: Any,
        det_names: Sequence[str],
        rows: Sequence[FrameRow],
        verdicts: Sequence[Verdict | None],
    ) -> list[FrameResult]:
        # A verdict a worker asked the LLM for is "not cached", as in a cold local scan.
        flags = getattr(self, "llm_cached", {}).get(name)
        if flags:
            verdicts = [
                None if v is None else replace(v, cached=flags.get((row[0], row[1]), v.cached))
                for v, row in zip(verdicts, rows, strict=True)
            ]
        return super().fuse(name, profile, bundle, det_names, rows, verdicts)

    def meta(self, rrds: Mapping[str, str], logs_meta: Mapping[str, Any]) -> dict[str, Any]:
        p1 = self.phase1
        if p1 is None:
            return super().meta(rrds, logs_meta)
        s, c = self.summary, p1.counters
        assembled = {k: int(getattr(s, k)) for k in COUNTERS if hasattr(s, k)}
        # Phase 2 re-reads what phase 1 stored: count each computation once, not as a hit too.
        s.detector_cache_hits = max(0, s.detector_cache_hits - c["detector_computations"])
        s.detector_computations += c["detector_computations"]
        s.llm_cache_hits = max(0, s.llm_cache_hits - c["llm_requests"])
        s.llm_requests += c["llm_requests"]
        if getattr(self.describer(), "expensive", False):
            s.describe_computations += c["describe_computations"]
        s.wall_s = round(s.wall_s + p1.seconds, 3)
        for name, err in p1.failed.items():
            s.warnings.append(f"{name}: Ray task failed ({err}); computed on the driver")
        meta = super().meta(rrds, logs_meta)
        meta["executor"] = {
            "kind": "ray",
            "address": p1.address,
            "nodes": p1.nodes,
            "tasks": p1.tasks,
            "compute_s": round(p1.seconds, 3),
            "fit_s": round(p1.fit_s, 3),
            "task_s": dict(p1.task_s),
            "task_errors": dict(p1.errors),
            "cache_access": p1.cache_access,
            "workers": p1.workers,
            "compute": dict(c),
            "assemble": assembled,
            "failed_tasks": dict(p1.failed),
            "llm_limiter": p1.limiter,
        }
        return meta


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


def _profiles(cfg: ScanConfig, paths: Sequence[Path]) -> list[str]:
    if cfg.profile != "auto":
        return [cfg.profile]
    from logscan.logs import open_log

    found: set[str] = set()
    for path in paths:
        try:
            with open_log(path) as lg:
                found.add(profile_of(lg.info))
        except LogscanError:
            continue  # the assembly pass reports the broken log
    return sorted(found)


def run_ray(
    cfg: ScanConfig,
    root: Path | str,
    out: Path | str,
    *,
    progress: Progress | None = None,
    cache: Cache | None = None,
    options: RayOptions | None = None,
) -> Run:
    """Scan ``root`` into ``out`` on Ray; same outputs as ``Scanner(cfg, root, out).run()``."""
    ray = _import_ray()
    opts = options or RayOptions(address=getattr(cfg, "ray_address", "") or "")
    started = _ensure_ray(ray, opts)
    try:
        return _RayScan(ray, cfg, Path(root), Path(out), progress or Progress(), cache, opts).run()
    finally:
        if started:
            ray.shutdown()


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


class _RayScan:
    """One distributed scan: fit on the driver, fan out, merge, assemble."""

    def __init__(
        self,
        ray: Any,
        cfg: ScanConfig,
        root: Path,
        out: Path,
        progress: Progress,
        cache: Cache | None,
        opts: RayOptions,
    ) -> None:
        self.ray, self.cfg, self.root, self.opts = ray, cfg, root, opts
        self.progress = progress
        self.assembler = _AssembleScanner(cfg, root, out, progress=progress, cache=cache)
        self.assembler.llm_cached = {}

    def _actor(self, cls: type, *args: Any, **options: Any) -> Any:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        strategy = NodeAffinitySchedulingStrategy(node_id=node_id(), soft=False)
        return (
            self.ray.remote(cls)
            .options(num_cpus=0, scheduling_strategy=strategy, **options)
            .remote(*args)
        )

    def run(self) -> Run:
        from logscan.logs import find_logs

        ray, cfg, asm, opts = self.ray, self.cfg, self.assembler, self.opts
        start = time.perf_counter()
        nominal = asm.models.nominal_dir(self.root)
        paths = [p for p in find_logs(self.root) if not _inside(p, nominal)]
        bundles = {p: pack_bundle(asm.models.bundle(p)) for p in _profiles(cfg, paths)}
        bundles_ref = ray.put(bundles)
        fit_s = time.perf_counter() - start
        main = asm.cache
        nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        use_server = opts.cache_access == "actor" or (
            opts.cache_access == "auto" and (main.path is None or nodes > 1)
        )
        server = self._actor(CacheServer, main, max_concurrency=8) if use_server else None
        limiter = None
        judge = backend_class(cfg.llm)
        if judge is not None and judge.remote:  # a shared endpoint; an embedded model is per worker
            lease_s = cfg.llm.timeout_s * (cfg.llm.max_retries + 1) + 60.0
            limiter = self._actor(
                LeaseLimiter,
                cfg.llm.concurrency,
                opts.llm_requests_per_s,
                lease_s,
                max_concurrency=10_000,
            )
            asm.limiter = ActorLimiter(limiter)
        dispatch: _Dispatch = _ActorPool(ray, opts) if opts.actors > 0 else _Dispatch(ray, opts)
        pending: dict[Any, str] = {}
        try:
            try:
                phase1 = self._fan_out(dispatch, bundles_ref, paths, server, limiter, pending)
            finally:
                for ref in pending:  # interrupted: leave no task running for nobody
                    with contextlib.suppress(Exception):
                        ray.cancel(ref)
                dispatch.close()
            phase1.limiter = ray.get(limiter.stats.remote()) if limiter is not None else None
            phase1.fit_s = fit_s
            phase1.seconds = time.perf_counter() - start
            phase1.cache_access = "actor" if server is not None else "file"
            asm.phase1 = phase1
            return asm.run()
        finally:
            for handle in (server, limiter):
                if handle is not None:
                    ray.kill(handle)

    def _fan_out(
        self,
        dispatch: _Dispatch,
        bundles_ref: Any,
        paths: Sequence[Path],
        server: Any,
        limiter: Any,
        pending: dict[Any, str],
    ) -> Phase1:
        """Submit one task per log; merge each shard into the run's cache as it arrives."""
        ray, opts, asm = self.ray, self.opts, self.assembler
        main = asm.cache
        nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        queue: deque[TaskSpec] = deque()
        for path in paths:
            name = log_id(path, self.root)
            spec = TaskSpec(
                cfg=self.cfg,
                root=str(self.root.resolve()),
                path=str(path.resolve()),
                name=name,
                cache_path=str(main.path.resolve()) if main.path is not None else None,
                cache_access=opts.cache_access,
                driver_node=node_id(),
                cache_server=server,
                limiter=limiter,
                progress=opts.worker_progress,
                threads=opts.threads_per_task,
            )
            queue.append(spec)
        label = f"ray: {len(paths)} logs on {nodes} node(s)"
        self.progress.log_started(label, len(paths))
        totals = dict.fromkeys(COUNTERS, 0)
        failed: dict[str, str] = {}
        errors: dict[str, str] = {}
        workers: dict[str, int] = {}
        task_s: dict[str, float] = {}
        while queue or pending:
            while queue and dispatch.ready():
                spec = queue.popleft()
                pending[dispatch.submit(spec, bundles_ref)] = spec.name
            done, _ = ray.wait(list(pending), num_returns=1)
            name = pending.pop(done[0])
            dispatch.done(done[0])
            try:
                res: TaskResult = ray.get(done[0])
            except ray.exceptions.RayError as err:
                failed[name] = type(err).__name__
                log.warning(
                    "ray task for %s failed after retries (%s); assembling computes it", name, err
                )
                self.progress.frames_done(1)
                continue
            merge_shards(main, [res.entries])  # merged as it arrives: a killed driver resumes
            for k in COUNTERS:
                totals[k] += int(res.counters.get(k, 0))
            if res.error:
                errors[name] = res.error
            asm.llm_cached[name] = res.llm_cached
            task_s[name] = round(res.seconds, 3)
            key = f"{res.node[:8]}:{res.pid}"
            workers[key] = workers.get(key, 0) + 1
            self.progress.frames_done(1)
        self.progress.log_finished(label, None)
        return Phase1(
            address=opts.address or "local",
            nodes=nodes,
            tasks=len(paths),
            seconds=0.0,
            counters=totals,
            failed=failed,
            errors=errors,
            workers=workers,
            cache_access="",
            task_s=task_s,
        )


__all__ = ["Phase1", "RayOptions", "run_ray"]
