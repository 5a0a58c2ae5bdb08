"""The compute side of ``--executor ray``: what one Ray task (or actor call) does for one log.

:func:`compute_log` builds an ordinary :class:`~logscan.pipeline.Scanner` with
recordings, thumbnails and the report off, over an
:class:`~logscan.distributed.overlay.OverlayCache`, runs ``Scanner.scan_log``
and returns the overlay's new entries (its shard) with a few counters. Detector
bundles arrive as tars of their saved folders and are loaded once per process.
Ray is imported only inside functions.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import shutil
import tarfile
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from logscan.cache import Cache
from logscan.config import ScanConfig
from logscan.distributed.limiter import ActorLimiter, LimitedBackend, Limiter
from logscan.distributed.overlay import (
    CacheReader,
    CacheViewReader,
    Entry,
    OverlayCache,
    SqliteReader,
)
from logscan.llm.registry import uses_llm
from logscan.models import ModelStore
from logscan.pipeline import Progress, Scanner
from logscan.records import FrameResult

CacheAccess = Literal["auto", "file", "actor"]

#: Counters a compute task reports (ScanSummary fields plus the shard size).
COUNTERS = (
    "describe_computations",
    "detector_computations",
    "detector_cache_hits",
    "llm_requests",
    "llm_cache_hits",
    "llm_undetermined",
    "shard_entries",
)


@dataclass(frozen=True)
class TaskSpec:
    """Everything a compute task needs; picklable, small."""

    cfg: ScanConfig
    root: str
    path: str
    name: str
    cache_path: str | None
    cache_access: CacheAccess
    driver_node: str
    cache_server: Any = None
    limiter: Any = None
    progress: Progress | None = None
    threads: int | None = None


@dataclass
class TaskResult:
    """What a compute task returns: its cache shard and what it did."""

    name: str
    entries: list[Entry]
    counters: dict[str, int]
    llm_cached: dict[tuple[str, int], bool]
    error: str | None
    node: str
    pid: int
    seconds: float


# --------------------------------------------------------------------------- scanners
class LimitedScanner(Scanner):
    """A Scanner whose LLM backend takes a lease from the global limiter per request."""

    limiter: Limiter | None = None

    def monitor(self, profile: str) -> Any | None:
        if self.limiter is not None and self._backend is None and uses_llm(self.cfg.llm):
            super().monitor(profile)  # builds the backend once ...
            self._backend = LimitedBackend(self._backend, self.limiter)
            self._monitors.clear()  # ... and the monitors again, over the wrapped one
        return super().monitor(profile)


class _PreloadedModels(ModelStore):
    """Bundles fitted on the driver; a profile it did not ship is fitted as locally."""

    def __init__(
        self, cfg: ScanConfig, cache: Cache, root: Path, bundles: Mapping[str, Any]
    ) -> None:
        super().__init__(cfg, cache)
        self._preloaded = dict(bundles)
        self.nominal_dir(root)

    def _get(self, profile: str) -> Any | None:
        if profile in self._preloaded:
            return self._preloaded[profile]
        return super()._get(profile)


class _ComputeScanner(LimitedScanner):
    """Phase 1 on a worker: per-log compute into an overlay cache, no outputs."""

    def __init__(
        self,
        spec: TaskSpec,
        cache: OverlayCache,
        bundles: Mapping[str, Any],
        limiter: Limiter | None,
    ) -> None:
        cfg = replace(spec.cfg, recordings=False, thumbnails=False, report=False)
        root = Path(spec.root)
        super().__init__(
            cfg, root, Path(tempfile.gettempdir()), progress=spec.progress, cache=cache
        )
        self.models = _PreloadedModels(cfg, cache, root, bundles)
        self.limiter = limiter


# --------------------------------------------------------------------------- bundles
def pack_bundle(bundle: Any | None) -> bytes | None:
    """A fitted bundle as a tar of its saved folder (the documented, pickle-free format)."""
    if bundle is None:
        return None
    with tempfile.TemporaryDirectory(prefix="logscan-bundle-") as tmp:
        bundle.save(Path(tmp) / "b")
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
            tar.add(Path(tmp) / "b", arcname="b", filter=_plain_member)
        return buf.getvalue()


def _plain_member(info: tarfile.TarInfo) -> tarfile.TarInfo:
    """Drop times and owners so one bundle always packs to the same bytes (same digest)."""
    info.mtime, info.uid, info.gid, info.uname, info.gname = 0, 0, 0, "", ""
    return info


_UNPACKED: dict[str, Any] = {}


def unpack_bundle(data: bytes | None) -> Any | None:
    """Load a packed bundle once per worker process (kept under the temp dir by digest)."""
    if data is None:
        return None
    digest = hashlib.sha256(data).hexdigest()[:24]
    if digest in _UNPACKED:
        return _UNPACKED[digest]
    from logscan.detectors import DetectorBundle

    dest = Path(tempfile.gettempdir()) / "logscan-bundles" / digest
    if not dest.is_dir():
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{digest}.", dir=dest.parent))
        try:
            with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
                tar.extractall(tmp, filter="data")
            with contextlib.suppress(OSError):  # another worker of this node won the race
                (tmp / "b").rename(dest)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    _UNPACKED[digest] = DetectorBundle.load(dest)
    return _UNPACKED[digest]


# --------------------------------------------------------------------------- worker side
class ActorReader:
    """A :class:`CacheReader` that asks the cache-server actor (workers on other nodes)."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle

    def get(self, namespace: str, key: str) -> bytes | None:
        import ray

        value: bytes | None = ray.get(self.handle.get.remote(namespace, key))
        return value


class CacheServer:
    """The run's cache, read-only, for workers that cannot open the file (a Ray actor)."""

    def __init__(self, cache: Cache) -> None:
        self.reader = CacheViewReader(cache)

    def get(self, namespace: str, key: str) -> bytes | None:
        return self.reader.get(namespace, key)


def node_id() -> str:
    import ray

    return str(ray.get_runtime_context().get_node_id())


def _reader_for(spec: TaskSpec) -> CacheReader | None:
    has_file = spec.cache_path is not None and Path(spec.cache_path).is_file()
    same_node = node_id() == spec.driver_node
    if spec.cache_access == "actor" and spec.cache_server is not None:
        return ActorReader(spec.cache_server)
    if has_file and (spec.cache_access == "file" or same_node):
        assert spec.cache_path is not None
        return SqliteReader(spec.cache_path)
    if spec.cache_server is not None:
        return ActorReader(spec.cache_server)
    return SqliteReader(spec.cache_path) if has_file and spec.cache_path else None


def compute_log(spec: TaskSpec, bundles: Mapping[str, bytes | None]) -> TaskResult:
    """Phase 1 for one log (runs as a Ray task): compute into an overlay, return its shard."""
    start = time.perf_counter()
    if spec.threads is not None:
        import torch

        torch.set_num_threads(spec.threads)
    reader = _reader_for(spec)
    cache = OverlayCache(reader)
    limiter = ActorLimiter(spec.limiter) if spec.limiter is not None else None
    loaded = {p: unpack_bundle(b) for p, b in bundles.items()}
    scanner = _ComputeScanner(spec, cache, loaded, limiter)
    results: list[FrameResult] = []
    error: str | None = None
    try:
        results, _, _, _ = scanner.scan_log(
            Path(spec.path), spec.name, first_interval_id=0, thumbs={}, rrds={}
        )
    except Exception as err:  # the assembly pass reports it exactly as a local scan would
        error = f"{type(err).__name__}: {err}"
    finally:
        if isinstance(reader, SqliteReader):
            reader.close()
    s = scanner.summary
    counters = {
        "describe_computations": s.describe_computations,
        "detector_computations": s.detector_computations,
        "detector_cache_hits": s.detector_cache_hits,
        "llm_requests": 0,
        "llm_cache_hits": 0,
        "llm_undetermined": 0,
    }
    for mon in scanner._monitors.values():
        st = mon.stats
        counters["llm_requests"] += int(getattr(st, "requests", 0))
        counters["llm_cache_hits"] += int(getattr(st, "cache_hits", 0))
        counters["llm_undetermined"] += int(getattr(st, "undetermined", 0))
    entries = cache.shard()
    counters["shard_entries"] = len(entries)
    return TaskResult(
        name=spec.name,
        entries=entries,
        counters=counters,
        llm_cached={(r.topic, r.t_ns): r.verdict.cached for r in results if r.verdict is not None},
        error=error,
        node=node_id(),
        pid=os.getpid(),
        seconds=time.perf_counter() - start,
    )


class ComputeActor:
    """A long-lived compute worker (``RayOptions.actors``): models stay loaded across logs."""

    def compute(self, spec: TaskSpec, bundles: Mapping[str, bytes | None]) -> TaskResult:
        return compute_log(spec, bundles)


__all__ = [
    "COUNTERS",
    "ActorReader",
    "CacheAccess",
    "CacheServer",
    "ComputeActor",
    "LimitedScanner",
    "TaskResult",
    "TaskSpec",
    "compute_log",
    "node_id",
    "pack_bundle",
    "unpack_bundle",
]
