"""The compute side of ``--executor ray``: what one Ray task (or actor call) does for one log.

:func:`compute_log` builds a :class:`~logscan.pipeline.context.ScanContext` over an
:class:`~logscan.distributed.overlay.OverlayCache`, runs the same
:func:`~logscan.pipeline.log_scan.scan_one` as a local scan with no sinks, and
returns the log's outcome (results, intervals, :class:`LogStats`) with the
overlay's new entries (its shard). Detector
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from logscan.cache import Cache
from logscan.config import ScanConfig
from logscan.distributed.limiter import ActorLimiter
from logscan.distributed.overlay import (
    CacheReader,
    CacheViewReader,
    Entry,
    OverlayCache,
    SqliteReader,
)
from logscan.outputs.sinks import OutputSink, RecordingSink, ThumbnailSink
from logscan.pipeline.context import ScanContext
from logscan.pipeline.executors import finish_log
from logscan.pipeline.log_scan import scan_one
from logscan.pipeline.records import LogOutcome
from logscan.pipeline.run import Progress

CacheAccess = Literal["auto", "file", "actor"]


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
    #: The run directory, where the task writes the log's thumbnails and recording
    #: itself (``None``: the driver writes them, replaying the log's frames).
    run_dir: str | None = None
    thumbnails: bool = False
    recordings: bool = False
    #: A window task (``distributed.windows``): only these ``[lo, hi)`` log-time frames,
    #: for their cache shard; no outputs, and its result is not the log's.
    window: tuple[int, int] | None = None


@dataclass
class TaskResult:
    """What a compute task returns: the log's outcome and its cache shard, and, where it
    wrote the log's outputs, its thumbnail per frame and its recording (run-relative)."""

    outcome: LogOutcome
    entries: list[Entry]
    node: str
    pid: int
    seconds: float
    outputs: LogOutputs | None = None

    @property
    def name(self) -> str:
        return self.outcome.name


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
    """Phase 1 for one log (runs as a Ray task): ``scan_one`` into an overlay, return its shard."""
    start = time.perf_counter()
    if spec.threads is not None:
        import torch

        torch.set_num_threads(spec.threads)
    reader = _reader_for(spec)
    cache = OverlayCache(reader)
    limiter = ActorLimiter(spec.limiter) if spec.limiter is not None else None
    loaded = {p: unpack_bundle(b) for p, b in bundles.items()}
    ctx = ScanContext.from_config(
        spec.cfg, cache=cache, progress=spec.progress, limiter=limiter, bundles=loaded
    )
    ctx.models.nominal_dir(Path(spec.root))  # a profile not shipped is fitted as locally
    sinks = per_log_sinks(spec) if spec.window is None else []
    try:
        outcome = scan_one(ctx, Path(spec.path), spec.name, sinks, window=spec.window)
        finish_log(sinks, outcome)  # thumbnails highlighted, recording committed, here
    finally:
        if isinstance(reader, SqliteReader):
            reader.close()
    return TaskResult(
        outcome=outcome,
        entries=cache.shard(),
        node=node_id(),
        pid=os.getpid(),
        seconds=time.perf_counter() - start,
        outputs=(
            LogOutputs.of(spec.name, sinks, outcome)
            if spec.run_dir is not None and spec.window is None
            else None
        ),
    )


@dataclass(frozen=True)
class LogOutputs:
    """The per-log outputs a task wrote: per ``(topic, t_ns)`` its thumbnail (run-relative
    path, frame width), and the recording's path."""

    thumbs: Mapping[tuple[str, int], tuple[str, int]]
    recording: str | None

    @classmethod
    def of(cls, name: str, sinks: Sequence[OutputSink], outcome: LogOutcome) -> LogOutputs:
        thumbs: dict[tuple[str, int], tuple[str, int]] = {}
        recording = None
        for sink in sinks:
            if isinstance(sink, ThumbnailSink):
                thumbs = sink.written(name)
            elif isinstance(sink, RecordingSink) and outcome.result is not None:
                recording = sink.recordings.get(name)
        return cls(thumbs, recording)


def per_log_sinks(spec: TaskSpec) -> list[OutputSink]:
    """The sinks of the outputs that depend on one log only (none without a run directory)."""
    if spec.run_dir is None:
        return []
    run_dir = Path(spec.run_dir)
    sinks: list[OutputSink] = []
    if spec.thumbnails:
        sinks.append(ThumbnailSink(run_dir))
    if spec.recordings:
        sinks.append(RecordingSink(run_dir))
    return sinks


class ComputeActor:
    """A long-lived compute worker (``RayOptions.actors``): models stay loaded across logs."""

    def compute(self, spec: TaskSpec, bundles: Mapping[str, bytes | None]) -> TaskResult:
        return compute_log(spec, bundles)


__all__ = [
    "ActorReader",
    "CacheAccess",
    "CacheServer",
    "ComputeActor",
    "LogOutputs",
    "TaskResult",
    "TaskSpec",
    "compute_log",
    "node_id",
    "pack_bundle",
    "per_log_sinks",
    "unpack_bundle",
]
