"""A find result is a folder a reviewer works in like a run: report, verdicts, blueprints, clips."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from browser_util import artifacts_dir, chromium, needs_chromium
from search_tree import SCENARIO
from typer.testing import CliRunner

from logscan.cli import app
from logscan.search import search, write_result
from logscan.search.result import FIND_FILE, export_clips, load_hits


@pytest.fixture(scope="module")
def result(scanned: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("find") / "truck"
    hits, held, query, runs = search(scanned, "traffic light on a truck", top=4)
    assert write_result(out, hits, held, query, runs) == out / "index.html"
    return out


def test_the_result_folder_holds_the_hits_as_a_run(result: Path) -> None:
    ivs = pd.read_parquet(result / "intervals.parquet")
    frames = pd.read_parquet(result / "results.parquet")
    hits = load_hits(result)
    assert list(ivs["id"]) == [h["rank"] for h in hits] == list(range(1, len(hits) + 1))
    assert set(frames["interval_id"].dropna()) == set(ivs["id"])
    hit_frames = frames[frames["interval_id"].notna()]
    assert (hit_frames["score_similarity"] > 0).all()
    # beside the hits, each log's first frame: the page's times count from the log's start
    firsts = frames[frames["interval_id"].isna()]
    assert set(firsts["log"]) <= set(ivs["log"]) and firsts["score_similarity"].isna().all()
    starts = frames.groupby("log")["t_ns"].min()
    for h in hits:
        assert (h["start_ns"] - starts[h["result_log"]]) / 1e9 == pytest.approx(
            h["start_s"], abs=1e-6
        )
    for t in frames["thumb"]:
        assert t and (result / t).is_file()  # copied: the result stands alone
    for h in hits:
        assert Path(h["blueprint"]).is_file() and h["blueprint"].endswith(f"hit-{h['rank']}.rbl")
    doc = json.loads((result / FIND_FILE).read_text())
    assert doc["query"] == "“traffic light on a truck”" and len(doc["runs"]) == 1
    meta = json.loads((result / "run.json").read_text())
    assert all(Path(p).is_file() for p in meta["rrd"].values())


def test_a_verdict_on_a_hit_is_recorded_in_the_result(result: Path) -> None:
    res = CliRunner().invoke(app, ["review", str(result), "--confirm", "1", "--note", "truck"])
    assert res.exit_code == 0, res.output
    reviews = json.loads((result / "reviews.json").read_text())["reviews"]
    assert [r["verdict"] for r in reviews.values()] == ["confirmed"]
    assert "recording:" not in res.output  # the source run's recordings are left alone
    assert "confirmed" in (result / "index.html").read_text()


def test_export_clips_takes_a_find_result(result: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(
        app, ["export", str(result), "--clips", "--pad", "1s", "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    clips = sorted(tmp_path.glob("*.mcap"))
    assert len(clips) == len(load_hits(result))
    from logscan.logs import open_log

    first = load_hits(result)[0]
    with open_log(next(c for c in clips if c.name.endswith("_hit1.mcap"))) as lg:
        assert lg.info.start_ns >= first["start_ns"] - 1_000_000_000 - 1
        assert lg.info.end_ns <= first["end_ns"] + 1_000_000_000 + 1
    assert export_clips(result, pad_ns=0, dest=tmp_path / "again")


@needs_chromium
def test_the_result_page_shows_each_hit_with_its_keyframe(result: Path, tmp_path: Path) -> None:
    dom, console = chromium((result / "index.html").as_uri(), tmp_path, "--dump-dom")
    assert not [c for c in console if "Uncaught" in c]
    assert "logscan find · “traffic light on a truck”" in dom
    for h in load_hits(result):  # every hit in the queue with its keyframe
        assert f'alt="keyframe of interval {h["rank"]}"' in dom
    assert "similarity" in dom and SCENARIO[0] in dom
    shot = artifacts_dir(tmp_path) / "find-result.png"
    chromium(
        (result / "index.html").as_uri(),
        tmp_path,
        f"--screenshot={shot}",
        "--window-size=1400,2400",
    )
    assert shot.stat().st_size > 10_000
