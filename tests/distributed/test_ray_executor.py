"""logscan.distributed: overlay cache, shard merge, global LLM limiter, scans on a local Ray cluster.

The Ray tests start one local cluster (``ray.init(num_cpus=2)``) for the module
and scan real sample logs (written by ``logscan_samplegen`` into a temp folder)
judged by the loopback OpenAI-compatible server of ``tests/llm/fakeserver.py``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import json
import os
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from fakeserver import FakeLLMServer

from logscan.cache import Cache, make_key
from logscan.config import ScanConfig, load_config
from logscan.distributed import (
    LeaseLimiter,
    LimitedBackend,
    OverlayCache,
    RayOptions,
    SqliteReader,
    merge_shards,
    run_ray,
    windows,
)
from logscan.errors import CacheError, ConfigError
from logscan.pipeline import Progress, Run, scan
from logscan.records import interval_key

LOGS = [
    "drive/anomalous_stop_sign_01",
    "drive/strange_object_04",
    "drive/nominal_traffic_light_02",
    "nominal/drive_stop_sign_01",
    "nominal/drive_traffic_light_02",
]
SCORE_COLUMNS = ("score_embedding",)


# --------------------------------------------------------------------------- overlay / merge
def _rows(path: Path) -> list[tuple[str, str, bytes]]:
    with sqlite3.connect(path) as conn:
        return sorted(conn.execute("SELECT namespace, key, value FROM entries").fetchall())


def test_overlay_cache_reads_base_and_shards_only_new(tmp_path: Path) -> None:
    main = Cache(tmp_path / "c.sqlite")
    main.put("detect", make_key("a"), b"1.0")
    overlay = OverlayCache(SqliteReader(tmp_path / "c.sqlite"))
    assert overlay.get("detect", make_key("a")) == b"1.0"
    assert overlay.get("detect", make_key("b")) is None
    overlay.put_json("detect", make_key("b"), 2.5)
    overlay.put_many("llm", [(make_key("c"), b"{}")])
    assert overlay.get_json("detect", make_key("b")) == 2.5
    assert overlay.shard() == sorted(
        [("detect", make_key("b"), b"2.5"), ("llm", make_key("c"), b"{}")]
    )
    assert (overlay.hits["detect"], overlay.misses["detect"], overlay.base_hits) == (2, 1, 1)
    assert _rows(tmp_path / "c.sqlite") == [("detect", make_key("a"), b"1.0")]  # base untouched


def test_merge_shards_twice_adds_no_duplicates(tmp_path: Path) -> None:
    main = Cache(tmp_path / "c.sqlite")
    shard = [("detect", make_key(i), str(i).encode()) for i in range(5)]
    retry = [*shard[2:], ("llm", make_key("v"), b"{}")]  # a retried task re-sends some entries
    assert merge_shards(main, [shard]) == 5
    merge_shards(main, [retry, shard])
    rows = _rows(tmp_path / "c.sqlite")
    assert len(rows) == 6
    assert rows == sorted([*shard, ("llm", make_key("v"), b"{}")])


def test_sqlite_reader_missing_file_raises(tmp_path: Path) -> None:
    with pytest.raises(CacheError, match=r"nope\.sqlite.*not found"):
        SqliteReader(tmp_path / "nope.sqlite")


def test_sqlite_reader_never_writes(tmp_path: Path) -> None:
    Cache(tmp_path / "c.sqlite").put("ns", "k", b"v")
    reader = SqliteReader(tmp_path / "c.sqlite")
    assert reader.get("ns", "k") == b"v"
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        reader._conn().execute("DELETE FROM entries")


# --------------------------------------------------------------------------- limiter
async def _hammer(limiter: LeaseLimiter, n: int, hold_s: float) -> tuple[list[float], int]:
    """``n`` concurrent holders of a lease for ``hold_s``: their start times and peak overlap."""
    active = 0
    peak = 0
    starts: list[float] = []

    async def one() -> None:
        nonlocal active, peak
        lease = await limiter.acquire()
        starts.append(time.monotonic())
        active += 1
        peak = max(peak, active)
        await asyncio.sleep(hold_s)
        active -= 1
        await limiter.release(lease)

    await asyncio.gather(*(one() for _ in range(n)))
    return starts, peak


def test_lease_limiter_bounds_concurrency() -> None:
    limiter = LeaseLimiter(3)
    _, peak = asyncio.run(_hammer(limiter, 12, 0.02))
    assert peak == 3
    stats = asyncio.run(limiter.stats())
    assert (stats["granted"], stats["peak"], stats["active"]) == (12, 3, 0)


def test_lease_limiter_spaces_requests_by_rate() -> None:
    limiter = LeaseLimiter(10, requests_per_s=20.0)
    t0 = time.monotonic()
    starts, _ = asyncio.run(_hammer(limiter, 6, 0.0))
    late = np.sort(starts) - (t0 + np.arange(6) / 20.0)
    assert late.min() >= -0.002  # the k-th grant waits k/20 s, not all at once


def test_lease_limiter_reclaims_expired_lease() -> None:
    async def scenario() -> tuple[float, int]:
        limiter = LeaseLimiter(1, lease_s=0.1)
        await limiter.acquire()  # a worker that died holding its lease
        t0 = time.monotonic()
        await asyncio.wait_for(limiter.acquire(), timeout=2.0)
        return time.monotonic() - t0, limiter.expired

    waited, expired = asyncio.run(scenario())
    assert 0.05 <= waited < 1.0
    assert expired == 1


def test_limited_backend_caps_requests_to_real_server() -> None:
    from logscan.llm import LLMRequest, OpenAIBackend

    req = LLMRequest(messages=[{"role": "user", "content": "<scene>\n- car\n</scene>"}])

    async def burst(backend: Any) -> None:
        try:
            await asyncio.gather(*(backend.complete(req) for _ in range(8)))
        finally:
            await backend.aclose()

    with FakeLLMServer(latency_s=0.1) as server:
        os.environ.setdefault("OPENAI_API_KEY", "test-key")
        asyncio.run(burst(OpenAIBackend(base_url=server.base_url, model="fake-llm")))
        unlimited = server.max_inflight
        server.reset()
        limited = LimitedBackend(
            OpenAIBackend(base_url=server.base_url, model="fake-llm"), LeaseLimiter(2)
        )
        asyncio.run(burst(limited))
        assert unlimited > 2
        assert server.max_inflight == 2
        assert len(server.chat_requests) == 8 and limited.requests == 8
        assert limited.name == "openai"  # everything else passes through


def test_local_path_does_not_import_ray() -> None:
    code = (
        "import sys, logscan.pipeline, logscan.cli, logscan.distributed; "
        "from logscan.config import load_config; load_config(None, {'scan.executor': 'ray'}); "
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_run_ray_without_ray_installed_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees without the extra
    with pytest.raises(ConfigError, match=r"logscan\[ray\]"):
        run_ray(load_config(None, {"scan.executor": "ray"}), tmp_path, tmp_path / "run")


# --------------------------------------------------------------------------- on a Ray cluster
@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from logscan_samplegen.generate import generate_log, select

    root = tmp_path_factory.mktemp("logs")
    for spec in select(LOGS):
        generate_log(dataclasses.replace(spec, duration_s=8.0), root)
    (root / "drive" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n not really")  # fails in both
    return root


@pytest.fixture(scope="module")
def server() -> Iterator[FakeLLMServer]:
    with FakeLLMServer(latency_s=0.02) as srv:
        yield srv


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    ray = pytest.importorskip("ray")
    old = os.environ.get("OPENAI_API_KEY")
    os.environ["OPENAI_API_KEY"] = "test-key"  # workers inherit the driver's environment
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # KillOnce on workers
    yield ray
    ray.shutdown()
    if old is None:
        os.environ.pop("OPENAI_API_KEY", None)
    else:
        os.environ["OPENAI_API_KEY"] = old


def _cfg(server: FakeLLMServer, cache: Path, **scan: Any) -> ScanConfig:
    return load_config(
        None,
        {
            "llm.backend": "openai",
            "llm.openai.base_url": server.base_url,
            "llm.openai.model": "fake-llm",
            "llm.concurrency": 1,  # the global limit the fleet must respect
            "scan.detectors": ["embedding"],
            "scan.cache": str(cache),
            "scan.recordings": False,
            "scan.report": False,
            **{f"scan.{k}": v for k, v in scan.items()},
        },
    )


def _assert_same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Every column equal; MiniLM scores to float32 rounding (batch padding, see docs)."""
    assert list(a.columns) == list(b.columns)
    exact = [c for c in a.columns if c not in SCORE_COLUMNS]
    pd.testing.assert_frame_equal(a[exact], b[exact], check_exact=True)
    for c in SCORE_COLUMNS:
        np.testing.assert_allclose(a[c].to_numpy(), b[c].to_numpy(), rtol=1e-6, atol=1e-7)


@pytest.fixture(scope="module")
def local_run(tree: Path, server: FakeLLMServer, tmp_path_factory: pytest.TempPathFactory) -> Run:
    tmp = tmp_path_factory.mktemp("local")
    return scan(tree, _cfg(server, tmp / "cache.sqlite"), out=tmp / "run")


@pytest.fixture(scope="module")
def ray_cold(
    tree: Path,
    server: FakeLLMServer,
    cluster: Any,
    local_run: Run,
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Run, Path, int]:
    tmp = tmp_path_factory.mktemp("ray")
    server.reset()
    run = run_ray(_cfg(server, tmp / "cache.sqlite"), tree, tmp / "run")
    return run, tmp / "cache.sqlite", server.max_inflight


@pytest.mark.slow
def test_run_ray_matches_local_executor(local_run: Run, ray_cold: tuple[Run, Path, int]) -> None:
    run, _, max_inflight = ray_cold
    assert len(local_run.intervals) > 0 and local_run.summary["frames_flagged"] > 0
    _assert_same_rows(local_run.frames, run.frames)
    pd.testing.assert_frame_equal(local_run.intervals, run.intervals, check_exact=True)
    assert not run.frames.duplicated(["log", "topic", "t_ns"]).any()
    ex = run.meta["executor"]
    assert ex["tasks"] == 4 and ex["failed_tasks"] == {}
    assert list(ex["task_errors"]) == ["drive/broken.mcap"]  # reported once, by the assembly
    assert run.summary["errors"] == local_run.summary["errors"] and len(run.summary["errors"]) == 1
    for key in ("detector_computations", "llm_requests", "frames", "intervals", "logs_failed"):
        assert run.summary[key] == local_run.summary[key], key
    # One global LLM limit (llm.concurrency = 1) across both workers.
    assert max_inflight == 1
    assert ex["llm_limiter"]["granted"] == run.summary["llm_requests"] > 0


@pytest.mark.slow
def test_run_ray_warm_rerun_computes_nothing(
    tree: Path, server: FakeLLMServer, ray_cold: tuple[Run, Path, int], tmp_path: Path
) -> None:
    cold, cache, _ = ray_cold
    server.reset()
    opts = RayOptions(cache_access="actor", actors=1)  # cache-server reads, a compute-actor pool
    warm = run_ray(_cfg(server, cache), tree, tmp_path / "run", options=opts)
    ex = warm.meta["executor"]
    assert ex["cache_access"] == "actor" and len(ex["workers"]) == 1
    assert ex["compute"]["shard_entries"] == 0
    assert ex["compute"]["detector_computations"] == 0 and ex["compute"]["llm_requests"] == 0
    assert warm.summary["detector_computations"] == 0 and warm.summary["llm_requests"] == 0
    assert server.chat_requests == []
    pd.testing.assert_frame_equal(
        cold.frames.drop(columns="llm_cached"), warm.frames.drop(columns="llm_cached")
    )
    assert warm.frames["llm_cached"].dropna().all()


class KillOnce(Progress):
    """Kills the worker (``os._exit``) after its first batch of ``log``, on the first attempt only."""

    def __init__(self, marker: Path, log: str) -> None:
        self.marker, self.log, self.name = marker, log, ""

    def log_started(self, name: str, frames_expected: int) -> None:
        self.name = name

    def frames_done(self, n: int) -> None:
        if self.name == self.log and not self.marker.exists():
            self.marker.write_text(str(os.getpid()))
            os._exit(1)


@pytest.mark.slow
def test_run_ray_retries_killed_task_without_duplicate_rows(
    tree: Path,
    server: FakeLLMServer,
    local_run: Run,
    ray_cold: tuple[Run, Path, int],
    tmp_path: Path,
) -> None:
    _, cold_cache, _ = ray_cold
    marker = tmp_path / "killed"
    victim = "drive/anomalous_stop_sign_01.mcap"
    opts = RayOptions(worker_progress=KillOnce(marker, victim))
    run = run_ray(
        _cfg(server, tmp_path / "cache.sqlite", batch_size=4), tree, tmp_path / "run", options=opts
    )
    assert marker.exists(), "the worker was not killed"
    ex = run.meta["executor"]
    assert ex["failed_tasks"] == {}  # Ray retried the task and it finished
    assert not run.frames.duplicated(["log", "topic", "t_ns"]).any()
    _assert_same_rows(local_run.frames, run.frames)
    pd.testing.assert_frame_equal(local_run.intervals, run.intervals, check_exact=True)
    # Nothing lost, nothing twice: the merged cache holds exactly the cold run's keys.
    keys = {(ns, k) for ns, k, _ in _rows(tmp_path / "cache.sqlite")}
    assert keys == {(ns, k) for ns, k, _ in _rows(cold_cache)}


@pytest.mark.slow
def test_cli_scan_executor_ray_warm(
    tree: Path, server: FakeLLMServer, ray_cold: tuple[Run, Path, int], tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from logscan.cli import app

    _, cache, _ = ray_cold
    server.reset()
    args = ["scan", str(tree), "--executor", "ray", "--cache", str(cache), "--json"]
    args += ["--llm", server.base_url, "--llm-model", "fake-llm", "--detectors", "embedding"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
    assert result.exit_code == 1, result.output  # drive/broken.mcap fails, as locally
    summary = json.loads(result.stdout[result.stdout.index("{") :])
    assert summary["detector_computations"] == 0 and summary["llm_requests"] == 0
    assert server.chat_requests == []
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["executor"]["kind"] == "ray" and meta["config"]["executor"] == "ray"
    assert (tmp_path / "run" / "index.html").is_file() and len(meta["rrd"]) == 3


@pytest.mark.slow
def test_run_ray_in_memory_cache_matches_local(
    tree: Path,
    server: FakeLLMServer,
    local_run: Run,
    ray_cold: tuple[Run, Path, int],
    tmp_path: Path,
) -> None:
    memory = Cache(None)  # no cache file: workers read through the cache-server actor
    run = run_ray(_cfg(server, tmp_path / "unused.sqlite"), tree, tmp_path / "run", cache=memory)
    assert run.meta["executor"]["cache_access"] == "actor"
    assert not (tmp_path / "unused.sqlite").exists()
    _assert_same_rows(local_run.frames, run.frames)
    pd.testing.assert_frame_equal(local_run.intervals, run.intervals, check_exact=True)
    counts = {st.namespace: st.entries for st in memory.stats()}
    assert counts == {st.namespace: st.entries for st in Cache(ray_cold[1]).stats()}


def _events(path: Path) -> list[str]:
    """The interval entries of a recording (``/events`` text log)."""
    import rerun as rr

    out: list[str] = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path == "/events" and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(n for n in batch.schema.names if n.startswith("TextLog:text"))
            out += [str(v[0]) for v in batch.column(batch.schema.names.index(col)).to_pylist()]
    return out


@pytest.mark.slow
def test_run_ray_tasks_write_thumbnails_and_recordings_driver_reads_no_frame(
    tree: Path, server: FakeLLMServer, ray_cold: tuple[Run, Path, int], tmp_path: Path
) -> None:
    """Per-log outputs come from the tasks: the driver replays no log, and the recordings and
    thumbnails equal those the driver-side replay writes (``outputs = "driver"``)."""
    _, cache, _ = ray_cold
    runs = {}
    for mode in ("workers", "driver"):
        cfg = _cfg(server, cache, recordings=True, report=True)
        runs[mode] = run_ray(cfg, tree, tmp_path / mode, options=RayOptions(outputs=mode))
    ex = runs["workers"].meta["executor"]
    assert ex["outputs"] == "workers" and ex["replayed_logs"] == 0
    assert runs["driver"].meta["executor"]["replayed_logs"] == 3  # the broken log has none
    a, b = runs["workers"], runs["driver"]
    assert list(a.frames["thumb"]) == list(b.frames["thumb"]) and a.frames["thumb"].all()
    for rel in a.frames["thumb"]:
        assert (tmp_path / "workers" / rel).read_bytes() == (tmp_path / "driver" / rel).read_bytes()
    assert a.meta["rrd"] == b.meta["rrd"] and len(a.meta["rrd"]) == 3
    for log, rel in a.meta["rrd"].items():
        events = _events(tmp_path / "workers" / rel)
        assert events == _events(tmp_path / "driver" / rel)
        ivs = a.intervals[a.intervals["log"] == log]
        assert len(events) == len(ivs)
        for (_, iv), text in zip(ivs.sort_values("start_ns").iterrows(), events, strict=True):
            key = interval_key(log, str(iv["topic"]), int(iv["start_ns"]), int(iv["end_ns"]))
            assert text.startswith(f"interval {key} on ")  # the stable id, not a run-wide number
    assert (tmp_path / "workers" / "index.html").is_file()


@pytest.mark.slow
def test_run_ray_splits_long_logs_into_time_windows_frame_for_frame(
    tree: Path, server: FakeLLMServer, cluster: Any, local_run: Run, tmp_path: Path
) -> None:
    """With 2 s windows every 8 s log is split: window tasks compute the frames' scores and
    LLM answers, the logs' own tasks find them all cached, and the rows and intervals equal
    the local scan's frame for frame (no frame twice or missing at a window edge)."""
    server.reset()
    run = run_ray(
        _cfg(server, tmp_path / "cache.sqlite"), tree, tmp_path / "run",
        options=RayOptions(window_s=2.0),
    )  # fmt: skip
    # Every column equal but the provenance of the LLM answers: the log's own task read
    # them from the cache its window tasks filled in this run.
    same = [c for c in local_run.frames.columns if c != "llm_cached"]
    _assert_same_rows(local_run.frames[same], run.frames[same])
    assert not local_run.frames["llm_cached"].any() and run.frames["llm_cached"].all()
    pd.testing.assert_frame_equal(local_run.intervals, run.intervals, check_exact=True)
    assert not run.frames.duplicated(["log", "topic", "t_ns"]).any()
    win = run.meta["executor"]["windows"]
    assert win["logs_split"] == 3 and win["tasks"] == 12 and win["failed_tasks"] == {}
    # The windows did the work; the logs' own tasks computed nothing again.
    assert win["detector_computations"] > 0 and win["llm_requests"] > 0
    assert run.summary["detector_computations"] == 0 and run.summary["llm_requests"] == 0
    assert run.summary["detector_cache_hits"] == len(run.frames)
    assert run.summary["errors"] == local_run.summary["errors"]  # the broken log, once
    # window_s = 0 never splits
    assert windows.log_windows(next(tree.rglob("*.mcap")), 0.0, "log") == []


def test_log_windows_cover_the_log_once_and_only_long_indexed_logs(tree: Path) -> None:
    log = next(p for p in sorted(tree.rglob("*.mcap")) if p.name != "broken.mcap")
    ws = windows.log_windows(log, 2.0, "log")
    assert len(ws) == 4 and all(b - a == 2_000_000_000 for a, b in ws[:-1])
    assert all(a[1] == b[0] for a, b in itertools.pairwise(ws))  # contiguous: no gap, no overlap
    assert windows.log_windows(log, 4.0, "log") == []  # not longer than two windows
    assert windows.log_windows(log, 2.0, "header") == []  # header-time grids are not split
    assert windows.log_windows(tree / "drive" / "broken.mcap", 2.0, "log") == []
    assert len(windows.log_windows(log, 1e-9, "log")) == 8  # never shorter than 1 s
