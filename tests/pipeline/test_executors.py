"""The EXECUTORS registry: one contract run over every entry, and local == ray on tiny logs.

The logs are ROS 2 bag folders written by the real rosbags writer
(tests/coverage_logs.py: raw ``sensor_msgs/Image`` at 10 Hz, JSON perception on
``std_msgs/String``, a topic layout the sample logs do not use), plus one broken
MCAP. The LLM is the loopback OpenAI-compatible fake server.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from coverage_logs import write_ros2_drive
from fakeserver import FakeLLMServer

from logscan.config import ScanConfig, load_config
from logscan.errors import ConfigError
from logscan.logs import find_logs
from logscan.pipeline import EXECUTORS, Run, ScanContext, ScanJob, get_executor, log_id, scan
from logscan.pipeline.executors import ExecutorReport
from logscan.pipeline.run import inside
from logscan.records import Frame, FrameResult, Interval, SceneDescription

pytestmark = pytest.mark.slow


class Spy:
    """An OutputSink that records what it was told, in order."""

    def __init__(self) -> None:
        self.frames: list[tuple[str, str, int]] = []
        self.done: list[tuple[str, int | None]] = []
        self.run_done = 0

    def on_frame(self, log: str, frame: Frame, description: SceneDescription) -> None:
        self.frames.append((log, frame.topic, frame.t_ns))

    def on_log_done(
        self, log: str, results: Sequence[FrameResult] | None, intervals: Sequence[Interval]
    ) -> None:
        self.done.append((log, None if results is None else len(results)))

    def on_run_done(self, run_dir: Path, frames: Any, intervals: Any, meta: Any) -> None:
        self.run_done += 1


@pytest.fixture(scope="module")
def server() -> Iterator[FakeLLMServer]:
    with FakeLLMServer(anomaly_words=("giraffe",)) as srv:
        yield srv


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tiny") / "logs"
    (root / "nominal").mkdir(parents=True)
    (root / "drive").mkdir()
    for k in range(3):
        write_ros2_drive(root / "nominal" / f"n{k}", seconds=4.0, seed=k, perception_until_s=99)
    write_ros2_drive(root / "drive" / "a", seconds=4.0, seed=7, perception_until_s=99)
    write_ros2_drive(
        root / "drive" / "b", seconds=4.0, seed=8, perception_until_s=99, odd_frames=range(10, 20)
    )
    (root / "drive" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n not really")
    return root


def _cfg(server: FakeLLMServer, cache: Path) -> ScanConfig:
    os.environ.setdefault("LOGSCAN_TEST_KEY", "sk-test")
    return load_config(
        None,
        {
            "scan.detectors": ["embedding"],
            "scan.cache": str(cache),
            "llm.backend": "openai",
            "llm.openai.base_url": server.base_url,
            "llm.openai.model": "fake-llm",
            "llm.openai.api_key_env": "LOGSCAN_TEST_KEY",
            "llm.concurrency": 2,
            "fusion.detectors": ["embedding", "llm"],
        },
    )


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    ray = pytest.importorskip("ray")
    os.environ.setdefault("LOGSCAN_TEST_KEY", "sk-test")  # workers inherit the environment
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _job(cfg: ScanConfig, root: Path, sinks: Sequence[Spy]) -> ScanJob:
    ctx = ScanContext.from_config(cfg)
    nominal = ctx.models.nominal_dir(root)
    paths = [p for p in find_logs(root) if not inside(p, nominal)]
    return ScanJob(ctx, root, paths, [log_id(p, root) for p in paths], sinks)


@pytest.fixture(scope="module")
def reports(
    tree: Path,
    server: FakeLLMServer,
    tmp_path_factory: pytest.TempPathFactory,
    request: pytest.FixtureRequest,
) -> dict[str, tuple[ExecutorReport, Spy, ScanJob]]:
    """Every registered executor, run cold on its own cache over the same tree."""
    out = {}
    for name in EXECUTORS:
        if name == "ray":
            request.getfixturevalue("ray_cluster")
        spy = Spy()
        job = _job(_cfg(server, tmp_path_factory.mktemp(name) / "cache.sqlite"), tree, [spy])
        out[name] = (get_executor(name).run(job), spy, job)
    return out


@pytest.mark.parametrize("name", sorted(EXECUTORS))
def test_executor_contract(
    name: str, reports: dict[str, tuple[ExecutorReport, Spy, ScanJob]]
) -> None:
    report, spy, job = reports[name]
    # one outcome per log, in log order; the broken log fails in one line, the rest go on
    assert [o.name for o in report.outcomes] == list(job.names)
    failed = [o for o in report.outcomes if o.result is None]
    assert [o.name for o in failed] == ["drive/broken.mcap"]
    assert failed[0].error and "\n" not in failed[0].error
    # every sink hears of every log once, in order, after that log's frames
    assert [d[0] for d in spy.done] == list(job.names)
    assert dict(spy.done)["drive/broken.mcap"] is None
    ok = [o.result for o in report.outcomes if o.result is not None]
    for res in ok:
        assert dict(spy.done)[res.name] == len(res.results) > 0
        assert sum(f[0] == res.name for f in spy.frames) == len(res.results)
    # interval ids are unique and consecutive across the run
    ids = [iv.id for res in ok for iv in res.intervals]
    assert ids == list(range(len(ids))) and len(ids) >= 1
    for res in ok:
        own = {iv.id for iv in res.intervals}
        assert {r.interval_id for r in res.results if r.interval_id is not None} == own
    # the giraffe frames of drive/b are flagged; the stats count what was computed
    b = next(res for res in ok if res.name == "drive/b")
    assert b.stats.frames_flagged > 0 and b.stats.llm_requests > 0
    assert b.stats.detector_computations > 0


#: Per log, computed + cache hits is fixed; the split is not: drive/a and drive/b
#: share descriptions, and parallel Ray workers do not see each other's fresh entries.
PAIRS = (("detector_computations", "detector_cache_hits"), ("llm_requests", "llm_cache_hits"))


def _same_verdicts(a: Sequence[FrameResult], b: Sequence[FrameResult]) -> None:
    strip = [None if r.verdict is None else dataclasses.replace(r.verdict, cached=False) for r in a]
    assert strip == [
        None if r.verdict is None else dataclasses.replace(r.verdict, cached=False) for r in b
    ]


def test_executors_agree(reports: dict[str, tuple[ExecutorReport, Spy, ScanJob]]) -> None:
    if "ray" not in reports:
        pytest.skip("ray is not installed")
    local, ray = reports["local"][0], reports["ray"][0]
    for a, b in zip(local.outcomes, ray.outcomes, strict=True):
        assert a.name == b.name and a.error == b.error
        if a.result is None or b.result is None:
            assert a.result is b.result
            continue
        assert a.result.intervals == b.result.intervals
        assert [r.fused_flag for r in a.result.results] == [r.fused_flag for r in b.result.results]
        _same_verdicts(a.result.results, b.result.results)
        # counters come back from the workers, LLM ones included
        sa, sb = a.result.stats.counters(), b.result.stats.counters()
        # times (request, first token, server) are measured, not counted, and tokens follow
        # the requests made, which depend on which worker asks a shared description first
        skip = {k for pair in PAIRS for k in pair} | {
            k for k in sa if k.endswith(("_ms", "_tokens"))
        }
        assert {k: v for k, v in sa.items() if k not in skip} == {
            k: v for k, v in sb.items() if k not in skip
        }
        for done, hit in PAIRS:
            assert sa[done] + sa[hit] == sb[done] + sb[hit], (a.name, done)
    assert reports["ray"][1].frames == reports["local"][1].frames


def test_scan_writes_the_same_tables_with_either_executor(
    tree: Path,
    server: FakeLLMServer,
    reports: dict[str, Any],
    tmp_path: Path,
) -> None:
    if "ray" not in reports:
        pytest.skip("ray is not installed")
    runs: dict[str, Run] = {}
    for name in ("local", "ray"):
        cfg = _cfg(server, tmp_path / name / "cache.sqlite")
        runs[name] = scan(tree, cfg, out=tmp_path / name / "run", executor=get_executor(name))
    a, b = runs["local"], runs["ray"]
    # llm_cached: which of two identical descriptions asked first depends on the schedule
    keep = [c for c in a.frames.columns if c != "llm_cached"]
    pd.testing.assert_frame_equal(a.frames[keep], b.frames[keep], check_exact=True)
    pd.testing.assert_frame_equal(a.intervals, b.intervals, check_exact=True)
    assert a.meta["rrd"].keys() == b.meta["rrd"].keys() == {"drive/a", "drive/b"}
    assert b.meta["executor"]["kind"] == "ray" and "executor" not in a.meta
    for key in ("frames", "frames_flagged", "intervals", "logs_failed", "frames_unobserved"):
        assert a.summary[key] == b.summary[key], key
    for done, hit in PAIRS:
        assert a.summary[done] + a.summary[hit] == b.summary[done] + b.summary[hit], done


def test_unknown_executor_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown executor 'dask'"):
        get_executor("dask")


@pytest.mark.parametrize("name", sorted(EXECUTORS))
def test_entry_declares_its_options_and_builds_from_the_settings(name: str, tmp_path: Path) -> None:
    from logscan.cache import Cache
    from logscan.pipeline.executors import executor_from_config

    cls = EXECUTORS[name]
    assert cls.name == name and dataclasses.is_dataclass(cls.Options)
    assert EXECUTORS.options_type(name) is cls.Options
    cfg = load_config(None, {"executor": name})
    settings = ScanContext.from_config(cfg, cache=Cache(tmp_path / "c.sqlite")).settings
    built = executor_from_config(settings)
    assert type(built) is cls


def test_the_config_checks_the_executor_against_the_registry() -> None:
    from logscan.config import load_config

    with pytest.raises(ConfigError, match=r"scan.executor = 'dask' is not a known executor \(valid: 'local', 'ray'\)"):  # fmt: skip
        load_config(None, {"scan.executor": "dask"})
    assert load_config(None, {"scan.executor": "ray"}).executor == "ray"
