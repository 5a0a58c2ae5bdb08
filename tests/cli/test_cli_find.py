"""``logscan find`` and ``logscan review --confirm N --find-similar`` through the command line."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "search"))
from search_tree import SCENARIO, make_tree, scan

from logscan.cli import SUMMARIES, app

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("cli-find")
    tree = make_tree(tmp / "logs")
    scan(tree, tmp / "run", tmp / "c.sqlite")
    return tmp / "run"


def test_find_prints_the_ranked_moments_and_writes_the_page(run: Path, tmp_path: Path) -> None:
    out = tmp_path / "hits"
    res = runner.invoke(
        app, ["find", str(run), "traffic light on a truck", "--top", "3", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "moments like “traffic light on a truck”, in 1 run" in res.output
    assert f"page: {out / 'index.html'}" in res.output and (out / "index.html").is_file()
    assert f"logscan review {out} --confirm N" in res.output


def test_find_json_and_like_an_interval(run: Path, tmp_path: Path) -> None:
    ivs = pd.read_parquet(run / "intervals.parquet")
    iv = int(ivs[ivs["log"] == SCENARIO[0]]["id"].iloc[-1])
    res = runner.invoke(app, ["find", str(run), "--like", f"{run}:{iv}", "--by", "both", "--weight", "0.3",
                              "--where", "profile=driving", "--top", "5", "--json", "--no-page",
                              "--out", str(tmp_path / "like")])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["page"] is None and 0 < len(doc["hits"]) <= 5
    assert [h["rank"] for h in doc["hits"]] == list(range(1, len(doc["hits"]) + 1))
    assert {"score", "log", "topic", "start_ns", "end_ns", "keyframe", "path"} <= set(
        doc["hits"][0]
    )
    assert doc["query"] == f"interval {iv} of run ({SCENARIO[0]})"


@pytest.mark.parametrize(
    ("args", "code", "line"),
    [
        (["--by", "colour"], 2, "--by must be image, text or both"),
        (["--like", "nowhere"], 2, "use RUN:INTERVAL or LOG@TIME"),
        (
            ["--like", "drive/none.mcap@3"],
            1,
            "log 'drive/none.mcap': none of the runs searched has it",
        ),
        (["--where", "size=3"], 2, "--where 'size=3'"),
    ],
)
def test_find_usage_errors_are_one_line(run: Path, args: list[str], code: int, line: str) -> None:
    extra = [] if "--like" in args else ["a truck"]
    res = runner.invoke(app, ["find", str(run), *extra, *args])
    assert res.exit_code == code, res.output
    assert line in res.output and len(res.output.strip().splitlines()) == 1


def test_find_on_a_run_without_an_index_says_how_to_build_it(run: Path, tmp_path: Path) -> None:
    old = tmp_path / "old"
    shutil.copytree(run, old, ignore=shutil.ignore_patterns("index"))
    res = runner.invoke(app, ["find", str(old), "a truck"])
    assert res.exit_code == 1
    [line] = res.output.strip().splitlines()
    assert "no frame index: build it by scanning into the run again (logscan scan " in line
    assert f"--out {old}" in line


def test_review_confirm_find_similar_lists_the_hits(
    run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "run"
    shutil.copytree(run, mine)
    monkeypatch.chdir(tmp_path)  # the find result lands under ./reports/
    ivs = pd.read_parquet(mine / "intervals.parquet")
    iv = int(ivs[ivs["log"] == SCENARIO[0]]["id"].iloc[-1])
    res = runner.invoke(app, ["review", str(mine), "--confirm", str(iv), "--find-similar"])
    assert res.exit_code == 0, res.output
    assert "confirmed by" in res.output and f"moments like interval {iv} of run" in res.output
    assert list((tmp_path / "reports").glob("find-*/index.html"))
    bad = runner.invoke(app, ["review", str(mine), "--accept", str(iv), "--find-similar"])
    assert bad.exit_code == 1 and "--find-similar goes with --confirm N" in bad.output


def test_the_interval_card_shows_find_similar(run: Path) -> None:
    pages = list((run / "logs").glob("*.html"))
    text = "".join(p.read_text() for p in pages)
    assert f"logscan find {run} --like {run}:" in text
    assert "find" in SUMMARIES
