"""End to end: ``logscan scan`` on a subset of sample_logs/ with a real loopback LLM server.

The scan uses the fast detectors (embedding, mahalanobis) so the suite stays
quick; the LLM stage talks HTTP to the fake OpenAI-compatible server from
tests/llm/fakeserver.py.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from browser_util import artifacts_dir, chromium, needs_chromium
from fakeserver import FakeLLMServer
from typer.testing import CliRunner

import logscan
from logscan.cli import app

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LOGS = (
    "drive/anomalous_stop_sign_01.mcap",  # ROS 2 MCAP, Detection2DArray
    "drive/nominal_stop_sign_02.bag",  # ROS 1 bag
    "manip/semantic_distractor_01.mcap",
)
NOMINAL = (
    "nominal/drive_stop_sign_01.mcap",
    "nominal/drive_traffic_light_01.mcap",
    "nominal/drive_stop_sign_03.bag",
    "nominal/manip_baseline_01.mcap",
    "nominal/manip_baseline_02.mcap",
    "nominal/manip_baseline_03.mcap",
)


def _copy(names: tuple[str, ...], dest: Path) -> None:
    for name in names:
        src = SAMPLES / name
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, target)
        else:
            shutil.copy(src, target)


def _config(tmp: Path, server: FakeLLMServer) -> Path:
    cfg = tmp / "logscan.toml"
    cfg.write_text(
        f"""
[scan]
detectors = ["embedding", "mahalanobis"]
cache = "{tmp / "cache" / "cache.sqlite"}"

[llm]
backend = "openai"
concurrency = 4

[llm.openai]
base_url = "{server.base_url}"
model = "fake-llm"
api_key_env = "LOGSCAN_TEST_KEY"

[fusion]
detectors = ["embedding", "llm"]
"""
    )
    return cfg


@pytest.fixture(scope="module")
def server() -> Iterator[FakeLLMServer]:
    # The keyword oracle flags the anomalies of the drive samples ("stop sign on a billboard",
    # "traffic light on a truck") but not the ordinary billboards nominal drives pass.
    with FakeLLMServer(anomaly_words=("on a billboard", "on a truck", "on a poster")) as srv:
        yield srv


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tree") / "logs"
    _copy(LOGS + NOMINAL, root)
    return root


@pytest.fixture(scope="module")
def first(
    tree: Path, server: FakeLLMServer, tmp_path_factory: pytest.TempPathFactory
) -> logscan.Run:
    tmp = tmp_path_factory.mktemp("scan")
    os.environ["LOGSCAN_TEST_KEY"] = "sk-test-SECRET-4242"
    server.reset()
    run = logscan.scan(tree, _config(tmp, server), out=tmp / "run")
    run.meta["_tmp"] = str(tmp)
    run.meta["_requests"] = len(server.chat_requests)
    return run


@pytest.mark.slow
def test_scan_writes_one_row_per_sampled_frame(first: logscan.Run) -> None:
    frames = first.frames
    assert set(frames["log"]) == set(LOGS)
    # 2 Hz over ~20-26 s drives and ~10-12 s episodes
    per_log = frames.groupby("log").size()
    assert per_log["drive/anomalous_stop_sign_01.mcap"] in range(40, 54)
    assert per_log["manip/semantic_distractor_01.mcap"] in range(18, 26)
    assert (
        frames.groupby("log")["t_ns"]
        .apply(lambda t: t.diff().dropna().median())
        .between(0.45e9, 0.55e9)
        .all()
    )
    for col in (
        "description",
        "score_embedding",
        "flag_embedding",
        "score_llm",
        "flag_fused",
        "interval_id",
    ):
        assert col in frames.columns
    assert first.summary["logs_failed"] == 0
    on_disk = pd.read_parquet(first.dir / "results.parquet")
    assert len(on_disk) == len(frames)


@pytest.mark.slow
def test_scan_flags_the_billboard_interval(first: logscan.Run) -> None:
    truth = json.loads((SAMPLES / "groundtruth.json").read_text())["logs"][
        "drive/anomalous_stop_sign_01.mcap"
    ]
    ((start, end),) = truth["anomaly_intervals"]
    iv = first.intervals[first.intervals["log"] == "drive/anomalous_stop_sign_01.mcap"]
    assert len(iv) >= 1
    assert (iv["start_ns"] <= end).any() and (iv["end_ns"] >= start).any()
    nominal = first.frames[first.frames["log"] == "drive/nominal_stop_sign_02.bag"]
    assert nominal["flag_fused"].mean() < 0.2


@pytest.mark.slow
def test_scan_recording_holds_frames_scores_and_text(first: logscan.Run) -> None:
    from rerun.chunk import RrdReader

    rel = first.meta["rrd"]["drive/anomalous_stop_sign_01.mcap"]
    path = first.dir / rel
    assert path.stat().st_size > 10_000
    entities: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            ent = str(chunk.entity_path)
            entities[ent] = entities.get(ent, 0) + chunk.num_rows
    n_frames = int((first.frames["log"] == "drive/anomalous_stop_sign_01.mcap").sum())
    image_rows = [n for e, n in entities.items() if e.endswith("/image")]
    assert image_rows and image_rows[0] == n_frames, entities
    assert any("embedding" in e for e in entities), entities
    assert any("llm" in e or "reason" in e for e in entities), entities


@pytest.mark.slow
def test_scan_keeps_the_api_key_out_of_every_file(first: logscan.Run) -> None:
    tmp = Path(first.meta["_tmp"])
    for path in [*tmp.rglob("*"), *first.dir.rglob("*")]:
        if path.is_file():
            assert b"SECRET-4242" not in path.read_bytes(), path


@pytest.mark.slow
def test_rescan_of_unchanged_tree_computes_nothing(
    first: logscan.Run, tree: Path, server: FakeLLMServer
) -> None:
    tmp = Path(first.meta["_tmp"])
    before = len(server.chat_requests)
    again = logscan.scan(tree, tmp / "logscan.toml", out=tmp / "run-again")
    assert again.summary["detector_computations"] == 0
    assert again.summary["llm_requests"] == 0
    assert len(server.chat_requests) == before
    assert again.frames["llm_cached"].all()
    cols = [c for c in first.frames.columns if c not in ("thumb", "llm_cached")]
    pd.testing.assert_frame_equal(first.frames[cols], again.frames[cols])
    pd.testing.assert_frame_equal(first.intervals, again.intervals)


@needs_chromium
@pytest.mark.slow
@pytest.mark.browser
def test_scan_report_renders_in_chromium(first: logscan.Run, tmp_path: Path) -> None:
    dom, console = chromium((first.dir / "index.html").as_uri(), tmp_path, "--dump-dom")
    assert console == [], console
    assert 'data-ok="1"' in dom
    assert 'class="sortable intervals"' in dom
    assert "drive/anomalous_stop_sign_01.mcap" in dom
    shot = artifacts_dir(tmp_path) / "scan-index.png"
    chromium((first.dir / "index.html").as_uri(), tmp_path, f"--screenshot={shot}")
    assert shot.stat().st_size > 10_000


@pytest.mark.slow
def test_export_clips_hold_every_topic_over_the_padded_window(first: logscan.Run) -> None:
    from mcap.reader import make_reader

    result = CliRunner().invoke(app, ["export", str(first.dir), "--clips", "--pad", "2s"])
    assert result.exit_code == 0, result.output
    iv = first.intervals.iloc[0]
    clip = sorted((first.dir / "clips").glob(f"*interval{int(iv['id'])}.mcap"))[0]
    src_topics = set()
    with logscan_open(Path(first.meta["root"]) / str(iv["log"])) as lg:
        src_topics = {t.name for t in lg.info.topics}
    with open(clip, "rb") as fh:
        reader = make_reader(fh)
        times = []
        topics = set()
        for _s, ch, msg in reader.iter_messages():
            topics.add(ch.topic)
            times.append(msg.log_time)
    assert topics == src_topics
    assert min(times) >= int(iv["start_ns"]) - 2_000_000_000
    assert max(times) <= int(iv["end_ns"]) + 2_000_000_000


def logscan_open(path: Path):
    from logscan.logs import open_log

    return open_log(path)


def _frames_of(run: logscan.Run, logs: tuple[str, ...]) -> pd.DataFrame:
    """``run``'s rows of ``logs`` (in run order), without the columns that may differ by design."""
    cols = [c for c in run.frames.columns if c not in ("thumb", "llm_cached")]
    return run.frames.loc[run.frames["log"].isin(logs), cols].reset_index(drop=True)


#: The killed scan: the first scanned log of ``first`` (so its interval ids are the same in a
#: tree without the others), long enough to be killed mid-way through its detector stage.
KILLED = ("drive/anomalous_stop_sign_01.mcap",)
#: The fit-then-scan comparison: one log per profile, so both fitted bundles are used.
FITTED = ("drive/anomalous_stop_sign_01.mcap", "manip/semantic_distractor_01.mcap")


@pytest.mark.slow
def test_scan_killed_mid_way_resumes_to_identical_results(
    first: logscan.Run, tmp_path: Path
) -> None:
    # The same nominal set as ``first`` (so its fitted bundles apply), one log to scan.
    tree = tmp_path / "logs"
    _copy(KILLED + NOMINAL, tree)
    cfg = (Path(first.meta["_tmp"]) / "logscan.toml").read_text()
    cfg = cfg.replace(str(Path(first.meta["_tmp"]) / "cache"), str(tmp_path / "cache"))
    (tmp_path / "logscan.toml").write_text(cfg)
    # The resumed scan must reproduce the first one: give it the same fitted detectors
    # (bundles live beside the cache) but none of the first scan's cached results.
    shutil.copytree(Path(first.meta["_tmp"]) / "cache" / "models", tmp_path / "cache" / "models")
    cmd = [sys.executable, "-m", "logscan.cli", "scan", str(tree), "-c", str(tmp_path / "logscan.toml"),
           "--out", str(tmp_path / "run"), "--json"]  # fmt: skip
    env = dict(os.environ)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    cache = tmp_path / "cache" / "cache.sqlite"
    deadline = time.monotonic() + 240
    import sqlite3

    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)  # one log: after its first batch, little work is left to kill
        if cache.exists():
            try:
                n = (
                    sqlite3.connect(cache, timeout=1)
                    .execute("SELECT COUNT(*) FROM entries WHERE namespace='detect'")
                    .fetchone()[0]
                )
            except sqlite3.Error:
                continue
            if n > 40:
                break
    assert proc.poll() is None, "scan finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "run" / "results.parquet").exists()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    resumed = pd.read_parquet(tmp_path / "run" / "results.parquet")
    assert set(resumed["log"]) == set(KILLED)
    expected = _frames_of(first, KILLED)
    pd.testing.assert_frame_equal(expected, resumed[expected.columns].reset_index(drop=True))


@pytest.mark.slow
def test_scan_reports_a_broken_log_in_one_line_and_goes_on(
    first: logscan.Run, tree: Path, tmp_path: Path
) -> None:
    root = tmp_path / "logs"
    shutil.copytree(tree, root)
    (root / "drive" / "empty.mcap").write_bytes(b"")
    (root / "drive" / "notes.bag").write_text("not a bag")
    cfg = Path(first.meta["_tmp"]) / "logscan.toml"
    result = CliRunner().invoke(
        app, ["scan", str(root), "-c", str(cfg), "--out", str(tmp_path / "run"), "--json"]
    )
    assert result.exit_code == 1
    summary = json.loads(result.stdout[result.stdout.index("{") :])
    assert summary["logs_failed"] == 1  # the bag that is no bag
    assert summary["logs_skipped"] == 1  # a 0-byte file is an empty log, not a broken one
    assert summary["logs_skipped_by_reason"] == {"empty log": 1}
    assert summary["logs"] == summary["logs_scanned"] + 2 == len(LOGS) + 2
    errors = summary["errors"]
    assert any("notes.bag" in e for e in errors) and not any("empty.mcap" in e for e in errors)
    assert all("\n" not in e for e in errors)


@pytest.mark.slow
def test_changed_fusion_setting_recomputes_no_detector_or_llm(
    first: logscan.Run, tree: Path, server: FakeLLMServer
) -> None:
    tmp = Path(first.meta["_tmp"])
    cfg = (tmp / "logscan.toml").read_text().replace("[fusion]", '[fusion]\nmode = "k_of_n"\nk = 2')
    (tmp / "kofn.toml").write_text(cfg)
    before = len(server.chat_requests)
    run = logscan.scan(tree, tmp / "kofn.toml", out=tmp / "run-kofn")
    assert run.summary["detector_computations"] == 0
    assert len(server.chat_requests) == before
    both = first.frames["flag_embedding"] & first.frames["flag_llm"]
    assert list(run.frames["flag_fused"]) == list(both)


@pytest.mark.slow
def test_report_command_rebuilds_the_html_from_results(first: logscan.Run) -> None:
    index = first.dir / "index.html"
    index.unlink()
    result = CliRunner().invoke(app, ["report", str(first.dir)])
    assert result.exit_code == 0, result.output
    assert "drive/anomalous_stop_sign_01.mcap" in index.read_text()


@pytest.mark.slow
def test_view_command_selects_the_interval_in_a_blueprint(first: logscan.Run) -> None:
    iv = first.intervals.iloc[0]
    result = CliRunner().invoke(
        app, ["view", str(first.dir), "--interval", str(int(iv["id"])), "--dry-run"]
    )
    assert result.exit_code == 0, result.output
    parts = result.output.split()
    assert parts[1].endswith(".rrd") and parts[2].endswith(f".interval{int(iv['id'])}.rbl")
    assert Path(parts[2]).stat().st_size > 0
    missing = CliRunner().invoke(app, ["view", str(first.dir), "--interval", "999", "--dry-run"])
    assert missing.exit_code == 1 and "no interval 999" in missing.output


@pytest.mark.slow
def test_fit_then_scan_with_models_matches_fitting_on_the_fly(
    first: logscan.Run, tree: Path, tmp_path: Path
) -> None:
    cfg = Path(first.meta["_tmp"]) / "logscan.toml"
    result = CliRunner().invoke(
        app, ["fit", str(tree / "nominal"), "--out", str(tmp_path / "models"), "-c", str(cfg)]
    )
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "models" / "driving" / "manifest.json").read_text())
    assert {"embedding", "mahalanobis"} <= set(manifest["detectors"])
    # scanned with those bundles: one log per profile (no nominal folder beside them)
    logs = tmp_path / "logs"
    _copy(FITTED, logs)
    run = logscan.scan(
        logs, {"scan.models": str(tmp_path / "models"), "scan.detectors": ["embedding", "mahalanobis"],
               "llm.backend": "none", "scan.cache": str(tmp_path / "cache.sqlite")},
        out=tmp_path / "run",
    )  # fmt: skip
    assert list(run.frames["log"]) == list(_frames_of(first, FITTED)["log"])
    for d in ("embedding", "mahalanobis"):
        expected = _frames_of(first, FITTED)[f"score_{d}"]
        assert list(run.frames[f"flag_{d}"]) == list(_frames_of(first, FITTED)[f"flag_{d}"]), d
        assert run.frames[f"score_{d}"].notna().sum() == expected.notna().sum() > 0, d
