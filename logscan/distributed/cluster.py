"""How the Ray driver reaches its cluster: the options, starting or joining Ray, and the
two ways compute tasks are submitted (one task per log, or a pool of compute actors).

Ray is imported only inside functions (the local path never imports it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from logscan.distributed.worker import CacheAccess, ComputeActor, TaskSpec, compute_log
from logscan.errors import ConfigError
from logscan.pipeline.run import Progress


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


def import_ray() -> Any:
    try:
        import ray
    except ImportError as err:
        raise ConfigError(
            "executor 'ray' needs Ray: pip install 'logscan[ray]' (ray is not installed)"
        ) from err
    return ray


def ensure_ray(ray: Any, opts: RayOptions) -> bool:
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


class TaskDispatch:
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


class ActorPool(TaskDispatch):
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


__all__ = ["ActorPool", "RayOptions", "TaskDispatch", "ensure_ray", "import_ray"]
