"""``find`` on a scanned sample tree: the known instances first, several runs in one call."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from search_tree import NOMINAL_LOGS, SAMPLES, SCENARIO

import logscan
from logscan.errors import ConfigError
from logscan.search import SearchError, find, search
from logscan.search.hits import HIT_COLUMNS

GT = json.loads((SAMPLES / "groundtruth.json").read_text())["logs"]
QUERY_LOG, OTHER = SCENARIO


def _gt_interval(run: Path, log: str) -> int:
    """The run's interval of ``log`` that overlaps the log's ground-truth anomaly."""
    ivs = pd.read_parquet(run / "intervals.parquet")
    lo, hi = GT[log]["anomaly_intervals"][0]
    mine = ivs[(ivs["log"] == log) & (ivs["end_ns"] >= lo) & (ivs["start_ns"] <= hi)]
    assert len(mine), ivs[["id", "log", "start_ns", "end_ns"]]
    return int(mine["id"].iloc[0])


def _rank_of(hits: pd.DataFrame, logs: tuple[str, ...]) -> int:
    return int(hits[hits["log"].isin(logs)]["rank"].min())


@pytest.mark.parametrize("how", ["interval", "moment"])
def test_a_query_from_one_anomaly_ranks_the_other_log_of_its_scenario_above_every_nominal_frame(
    scanned: Path, how: str
) -> None:
    lo, hi = GT[QUERY_LOG]["anomaly_intervals"][0]
    like = (
        f"{scanned}:{_gt_interval(scanned, QUERY_LOG)}"
        if how == "interval"
        else f"{QUERY_LOG}@{(lo + hi) / 2e9 - pd.read_parquet(scanned / 'results.parquet').query('log == @QUERY_LOG')['t_ns'].min() / 1e9:.1f}"
    )
    hits = find(scanned, like=like, by="text", top=10)
    assert list(hits.columns) == list(HIT_COLUMNS)
    assert list(hits["rank"]) == list(range(1, len(hits) + 1))
    assert hits["score"].is_monotonic_decreasing
    assert OTHER in set(hits["log"])
    # the other drive of the scenario ranks above every hit of a nominal drive
    assert _rank_of(hits, (OTHER,)) < _rank_of(hits, NOMINAL_LOGS)
    other = hits[hits["log"] == OTHER].iloc[0]
    glo, ghi = GT[OTHER]["anomaly_intervals"][0]
    assert other["start_ns"] <= ghi and other["end_ns"] >= glo  # at the truck, not elsewhere
    # the query's own span is not a hit of itself
    own = hits[hits["log"] == QUERY_LOG]
    if how == "interval":
        ivs = pd.read_parquet(scanned / "intervals.parquet").set_index("id")
        iv = ivs.loc[_gt_interval(scanned, QUERY_LOG)]
        assert not ((own["start_ns"] >= iv["start_ns"]) & (own["end_ns"] <= iv["end_ns"])).any()


def test_a_text_query_finds_the_known_instance_first(scanned: Path) -> None:
    hits = logscan.find([scanned], "traffic light on a truck", top=3)  # the package's facade
    top = hits.iloc[0]
    assert top["log"] in SCENARIO
    lo, hi = GT[top["log"]]["anomaly_intervals"][0]
    assert top["start_ns"] <= hi and top["end_ns"] >= lo
    assert top["keyframe"] and Path(top["keyframe"]).is_file()
    assert Path(top["path"]).is_file() and top["path"].endswith(top["log"])
    assert top["description"] and "truck" in top["description"]


def test_where_filters_narrow_the_hits(scanned: Path) -> None:
    flagged = find(scanned, "traffic light on a truck", where=["flagged"], top=20)
    assert len(flagged) and flagged["flagged"].all()
    early = find(scanned, "a car on the road", where="time=0..5", top=20)
    assert len(early) and (early["end_s"] <= 5.0).all()
    one = find(scanned, "a car on the road", where=[f"log={NOMINAL_LOGS[0]}"], top=5)
    assert set(one["log"]) == {NOMINAL_LOGS[0]}
    cams = find(scanned, "a car on the road", where=["camera=/camera/front/*", "profile=driving"])
    assert len(cams) and all(t.startswith("/camera/front/") for t in cams["topic"])
    assert not len(find(scanned, "a car on the road", where="profile=manipulation"))
    with pytest.raises(ConfigError, match="--where 'colour=red'"):
        find(scanned, "x", where="colour=red")


def test_unreviewed_leaves_out_the_intervals_with_a_verdict(scanned: Path, tmp_path: Path) -> None:
    from logscan.review import set_verdict

    run = tmp_path / "run"
    shutil.copytree(scanned, run)
    iv = _gt_interval(run, OTHER)
    before = find(
        run, like=f"{run}:{_gt_interval(run, QUERY_LOG)}", by="text", where="flagged", top=20
    )
    assert iv in set(before["interval"])
    set_verdict(run, iv, "confirmed")
    after = find(
        run,
        like=f"{run}:{_gt_interval(run, QUERY_LOG)}",
        by="text",
        where=["flagged", "unreviewed"],
        top=20,
    )
    assert iv not in set(after["interval"])


def test_one_call_searches_two_runs_and_a_folder_of_runs(scanned: Path, tmp_path: Path) -> None:
    fleet = tmp_path / "fleet"
    shutil.copytree(scanned, fleet / "monday")
    shutil.copytree(scanned, fleet / "tuesday")
    one = find(scanned, "traffic light on a truck", top=4)
    two = find([fleet / "monday", fleet / "tuesday"], "traffic light on a truck", top=8)
    folder = find(fleet, "traffic light on a truck", top=8)
    assert set(two["run"]) == {"monday", "tuesday"}
    pd.testing.assert_frame_equal(two.drop(columns=["keyframe", "rrd", "run_dir", "path"]),
                                  folder.drop(columns=["keyframe", "rrd", "run_dir", "path"]))  # fmt: skip
    # the same moments, each found once per run, with the same scores
    assert sorted(two["score"].round(5))[::2] == sorted(one["score"].round(5))
    for _, h in two.iterrows():
        assert h["run_dir"].endswith(h["run"]) and Path(h["keyframe"]).is_relative_to(
            fleet / h["run"]
        )


def test_a_run_without_an_index_says_how_to_build_it(scanned: Path, tmp_path: Path) -> None:
    run = tmp_path / "old"
    shutil.copytree(scanned, run, ignore=shutil.ignore_patterns("index"))
    with pytest.raises(
        SearchError,
        match=r"no frame index: build it by scanning into the run again \(logscan scan .* --out ",
    ):
        find(run, "anything")
    with pytest.raises(SearchError, match="not a logscan run directory, and no run inside it"):
        find(tmp_path / "old" / "thumbs", "anything")


def test_search_keeps_the_frames_of_each_hit(scanned: Path) -> None:
    hits, held, query, runs = search(scanned, "traffic light on a truck", top=3)
    assert set(held["rank"]) == set(hits["rank"])
    for h in hits.to_dict("records"):
        mine = held[held["rank"] == h["rank"]]
        assert mine["t_ns"].min() == h["start_ns"] and mine["t_ns"].max() == h["end_ns"]
        assert mine["score"].max() == pytest.approx(h["score"])
    assert query.text is not None and query.image is None and len(runs) == 1
