"""Coverage end to end: logscan never calls a frame normal that it could not see.

Real logs written with the real writers (tests/coverage_logs.py), scanned with a
real loopback LLM server: a camera-only log and a camera-only nominal set, a log
whose perception stops (its later frames cannot be matched), and a log with
undecodable camera frames. Unit tests of the bookkeeping follow.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from coverage_logs import CAMERA, PERCEPTION, T0, S, write_ros1_corrupt, write_ros2_drive
from fakeserver import FakeLLMServer
from typer.testing import CliRunner

import logscan
from logscan.cli import app
from logscan.coverage import (
    CameraCoverage,
    CoverageError,
    count_coverage,
    coverage_warnings,
    images_only_note,
)
from logscan.errors import LogscanError
from logscan.records import PerceptionLink, SceneDescription, SceneObject

runner = CliRunner()


def _config(tmp: Path, server: FakeLLMServer, extra: str = "") -> Path:
    cfg = tmp / "logscan.toml"
    cfg.write_text(
        f"""
[scan]
detectors = ["embedding", "mahalanobis"]
cache = "{tmp / "cache" / "cache.sqlite"}"
thumbnails = false
{extra}

[llm]
backend = "openai"
concurrency = 2

[llm.openai]
base_url = "{server.base_url}"
model = "fake-llm"
api_key_env = "LOGSCAN_TEST_KEY"
"""
    )
    return cfg


@pytest.fixture(scope="module")
def server() -> Iterator[FakeLLMServer]:
    os.environ.setdefault("LOGSCAN_TEST_KEY", "sk-test")
    with FakeLLMServer(anomaly_words=("giraffe",)) as srv:
        yield srv


# -- a camera-only log and a camera-only nominal set ------------------------------------
@pytest.fixture(scope="module")
def camera_only(server: FakeLLMServer, tmp_path_factory: pytest.TempPathFactory) -> logscan.Run:
    tmp = tmp_path_factory.mktemp("camonly")
    root = tmp / "logs"
    (root / "nominal").mkdir(parents=True)
    (root / "drive").mkdir()
    for k in range(3):
        write_ros2_drive(root / "nominal" / f"cam_{k}", seed=10 + k)
    write_ros2_drive(root / "drive" / "camera_only", seed=99, odd_frames=range(40, 60))
    server.reset()
    run = logscan.scan(root, _config(tmp, server), out=tmp / "run")
    run.meta["_requests"] = len(server.chat_requests)
    return run


@pytest.mark.slow
def test_camera_only_log_is_scanned_from_its_images(camera_only: logscan.Run) -> None:
    s = camera_only.summary
    assert s["logs_failed"] == 0, s["errors"]
    frames = camera_only.frames
    assert len(frames) >= 15
    assert set(frames["description_state"]) == {"no_source"}
    # the image detector scores every frame, the text detector none, the LLM is never asked
    assert frames["score_mahalanobis"].notna().all()
    assert "score_embedding" not in frames.columns or frames["score_embedding"].isna().all()
    assert frames["llm_label"].isna().all() and camera_only.meta["_requests"] == 0
    assert s["llm_skipped_unobserved"] == len(frames)
    # judged from images: every frame has a fused verdict, made by the image detector
    assert frames["flag_fused"].notna().all()
    assert list(frames["flag_fused"]) == list(frames["flag_mahalanobis"])
    assert s["frames_no_source"] == len(frames) and s["frames_unobserved"] == 0
    assert s["logs_images_only"] == 1


@pytest.mark.slow
def test_camera_only_nominal_set_fits_the_image_detectors_with_one_note(
    camera_only: logscan.Run,
) -> None:
    notes = camera_only.summary["notes"]
    skipped = [n for n in notes if "text detectors" in n and "not fitted" in n]
    assert len(skipped) == 1 and "embedding" in skipped[0], notes
    assert "mahalanobis" in camera_only.meta["detectors"]
    assert "embedding" not in camera_only.meta["detectors"]
    images_only = [n for n in notes if "judged from images only" in n]
    assert len(images_only) == 1, notes
    assert images_only[0].startswith("drive/camera_only:")
    assert "owlvit" in images_only[0] and "vlm" in images_only[0]


@pytest.mark.slow
def test_camera_only_report_and_run_json_say_so(camera_only: logscan.Run) -> None:
    cams = camera_only.meta["logs"]["drive/camera_only"]["cameras"]
    n = len(camera_only.frames)
    assert cams[CAMERA]["no_source"] == n and cams[CAMERA]["coverage"] == 0.0
    assert camera_only.meta["logs"]["drive/camera_only"]["judged_from"] == "images"
    index = (camera_only.dir / "index.html").read_text()
    assert "judged from images only" in index and "images only" in index
    page = next((camera_only.dir / "logs").glob("*camera_only*.html")).read_text()
    assert "judged from images only" in page


# -- perception that stops: unmatched frames ------------------------------------------------
@pytest.fixture(scope="module")
def stops(server: FakeLLMServer, tmp_path_factory: pytest.TempPathFactory) -> logscan.Run:
    tmp = tmp_path_factory.mktemp("stops")
    root = tmp / "logs"
    (root / "nominal").mkdir(parents=True)
    (root / "drive").mkdir()
    for k in range(3):
        write_ros2_drive(root / "nominal" / f"per_{k}", seed=20 + k, perception_until_s=99)
    write_ros2_drive(root / "drive" / "perception_stops", seed=7, perception_until_s=2.0)
    write_ros1_corrupt(root / "drive" / "corrupt.bag")
    truth = {
        "drive/perception_stops": {"domain": "driving", "scenario": "strange_object",
                                   "anomaly_intervals": [[T0 + 5 * S, T0 + 6 * S]]},
        "drive/corrupt.bag": {"domain": "driving", "scenario": "nominal_stop_sign",
                              "anomaly_intervals": []},
    }  # fmt: skip
    (root / "groundtruth.json").write_text(json.dumps({"version": 1, "logs": truth}))
    server.reset()
    cfg = _config(tmp, server)
    run = logscan.scan(root, cfg, out=tmp / "run")
    run.meta["_requests"] = len(server.chat_requests)
    run.meta["_cfg"] = str(cfg)
    run.meta["_root"] = str(root)
    return run


def _log(run: logscan.Run, name: str):  # type: ignore[no-untyped-def]
    return run.frames[run.frames["log"] == name].sort_values("t_ns")


@pytest.mark.slow
def test_unmatched_frames_are_unobserved_never_normal(stops: logscan.Run) -> None:
    assert stops.summary["logs_failed"] == 0, stops.summary["errors"]
    f = _log(stops, "drive/perception_stops")
    early = f["t_ns"] < T0 + 2 * S - S // 10
    late = f["t_ns"] > T0 + 2 * S + S // 2
    assert set(f.loc[early, "description_state"]) == {"described"}
    assert set(f.loc[late, "description_state"]) == {"unmatched"}
    un = f[f["description_state"] == "unmatched"]
    assert len(un) >= 10
    assert un["score_embedding"].isna().all()  # no text score of an empty text
    assert un["llm_label"].isna().all()  # never asked, never "normal"
    assert un["flag_fused"].isna().all()  # never a fused False
    assert (f.loc[early, "perception_topic"] == PERCEPTION).all()
    # the LLM was asked about observed frames only (identical descriptions share one request)
    observed = stops.frames["description_state"].isin(["described", "empty"])
    assert stops.frames.loc[observed, "llm_label"].notna().all()
    assert 1 <= stops.meta["_requests"] <= int(observed.sum())
    assert stops.summary["llm_skipped_unobserved"] == int((~observed).sum())
    assert stops.summary["frames_unobserved"] == len(un)


@pytest.mark.slow
def test_low_coverage_warns_in_one_line(stops: logscan.Run) -> None:
    lines = [w for w in stops.summary["warnings"] if "covers" in w]
    assert len(lines) == 1, stops.summary["warnings"]
    line = lines[0]
    assert "\n" not in line
    for part in ("drive/perception_stops", CAMERA, PERCEPTION, "%", "lag", "tolerance_ms"):
        assert part in line, line
    cam = stops.meta["logs"]["drive/perception_stops"]["cameras"][CAMERA]
    assert cam["unmatched"] >= 10 and cam["coverage"] < 0.5
    assert cam["perception_topic"] == PERCEPTION


@pytest.mark.slow
def test_strict_fails_the_low_coverage_log(stops: logscan.Run, tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        ["scan", stops.meta["_root"], "-c", stops.meta["_cfg"], "--out", str(tmp_path / "r"),
         "--strict", "--json"],
    )  # fmt: skip
    assert res.exit_code == 1, res.output
    summary = json.loads(res.stdout[res.stdout.index("{") :])
    failed = [e for e in summary["errors"] if e.startswith("drive/perception_stops:")]
    assert len(failed) == 1 and "strict" in failed[0] and "\n" not in failed[0]
    assert summary["logs_failed"] == 1  # the other logs are still scanned


@pytest.mark.slow
def test_eval_counts_unobserved_frames_apart(stops: logscan.Run) -> None:
    res = runner.invoke(app, ["eval", str(stops.dir), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    det = data["driving"]["detectors"]
    # the anomaly lies where perception stopped: unobserved for text, LLM and fusion ...
    for d in ("embedding", "llm", "fused"):
        cell = det[d]["strange_object"]
        assert (cell["unobserved"], cell["tp"], cell["fn"]) == (1, 0, 0), (d, cell)
        assert cell["unobserved_steps"] >= 5
    # ... but the image detector saw it
    maha = det["mahalanobis"]["strange_object"]
    assert maha["unobserved"] == 0 and maha["tp"] + maha["fn"] == 1


@pytest.mark.slow
def test_undecodable_frames_are_counted_per_log(stops: logscan.Run) -> None:
    meta = stops.meta["logs"]["drive/corrupt.bag"]
    assert meta["corrupt_frames"] == 2
    assert meta["cameras"]["/front_cam/compressed"]["corrupt_frames"] == 2
    assert stops.summary["corrupt_frames"] == 2
    assert len(_log(stops, "drive/corrupt.bag")) == 8
    lines = [w for w in stops.summary["warnings"] if "could not be decoded" in w]
    assert len(lines) == 1 and lines[0].startswith("drive/corrupt.bag:")


# -- bookkeeping ------------------------------------------------------------------------------
def _desc(state: str, topic: str | None = "/p") -> SceneDescription:
    objs = (SceneObject("car"),) if state == "described" else ()
    return SceneDescription(objs, "annotations", state=state, topic=topic)  # type: ignore[arg-type]


def _link(**kw: object) -> PerceptionLink:
    base = dict(camera="/cam/a", topic="/perception/a", source="annotations",
                association="name", match_by="log_time", lag_ns=120_000_000,
                tolerance_ns=80_000_000)  # fmt: skip
    base.update(kw)
    return PerceptionLink(**base)  # type: ignore[arg-type]


def test_count_coverage_counts_states_per_camera() -> None:
    rows = [("/cam/a", _desc("described"))] * 3 + [("/cam/a", _desc("empty"))]
    rows += [("/cam/a", _desc("unmatched"))] * 6 + [("/cam/b", _desc("no_source", None))] * 2
    cov = count_coverage(["/cam/a", "/cam/b"], rows, {"/cam/a": _link()}, {"/cam/b": 3})
    a, b = cov["/cam/a"], cov["/cam/b"]
    assert (a.frames, a.observed, a.coverage) == (10, 4, 0.4)
    assert a.counts == {"described": 3, "empty": 1, "unmatched": 6, "no_source": 0}
    assert a.to_json()["lag_ms"] == 120.0 and a.to_json()["perception_topic"] == "/perception/a"
    assert (b.coverage, b.has_perception, b.corrupt) == (0.0, False, 3)


def test_coverage_warning_names_log_camera_topic_coverage_lag_and_fix() -> None:
    cov = count_coverage(
        ["/cam/a"], [("/cam/a", _desc("described"))] + [("/cam/a", _desc("unmatched"))] * 3,
        {"/cam/a": _link()},
    )  # fmt: skip
    (line,) = coverage_warnings("run/x.mcap", cov)
    for part in ("run/x.mcap", "/cam/a", "/perception/a", "25 %", "120 ms", "tolerance_ms"):
        assert part in line, line
    assert coverage_warnings("run/x.mcap", cov, min_coverage=0.2) == []


def test_no_warning_at_full_coverage_and_none_for_cameras_without_perception() -> None:
    full = count_coverage(["/c"], [("/c", _desc("described"))] * 10)
    assert coverage_warnings("l", full) == []
    none = count_coverage(
        ["/c"], [("/c", _desc("no_source", None))] * 4,
        {"/c": _link(camera="/c", topic=None, association="none", match_by="none")},
    )  # fmt: skip
    assert coverage_warnings("l", none) == []
    note = images_only_note("l", none, ["mahalanobis", "scod"])
    assert note is not None and note.startswith("l: ") and "mahalanobis, scod" in note
    assert images_only_note("l", full, ["mahalanobis"]) is None


def test_a_camera_without_a_link_counts_as_having_perception_when_any_frame_matched() -> None:
    cov = CameraCoverage("/c")
    for state in ("unmatched", "unmatched", "no_source"):
        cov.add(_desc(state))
    assert cov.has_perception and cov.coverage == 0.0
    assert issubclass(CoverageError, LogscanError)
    assert np.isclose(cov.frames, 3)


def test_cli_coverage_table_lists_cameras_below_full_coverage() -> None:
    from rich.console import Console

    from logscan.cli.scan import coverage_table

    logs = {
        "a.mcap": {"cameras": {"/cam": {"coverage": 1.0, "described": 10}}},
        "b.mcap": {"cameras": {"/cam/[x]": {"coverage": 0.25, "described": 1, "unmatched": 3,
                                            "perception_topic": "/perception/x", "lag_ms": 120.0}}},
    }  # fmt: skip
    table = coverage_table(logs)
    assert table is not None and table.row_count == 1
    console = Console(record=True, width=200)
    console.print(table)
    text = console.export_text()
    assert "b.mcap" in text and "/cam/[x]" in text and "25 %" in text and "120 ms" in text
    assert "a.mcap" not in text and "1 camera" in text
    assert coverage_table({"c.mcap": {"format": "mcap-ros2"}}) is None
