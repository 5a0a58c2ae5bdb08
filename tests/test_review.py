"""Review verdicts: stable interval ids, reviews.json (atomic, who/when), rescans, the report's state."""

from __future__ import annotations

import json
import re
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "outputs"))

from outputs_data import make_scan

from logscan.outputs.tables import intervals_frame, results_frame, write_parquet
from logscan.records import Interval
from logscan.reporting import review_queue
from logscan.review import (
    REVIEWS_FILE,
    ReviewError,
    interval_key,
    load_intervals,
    load_reviews,
    set_verdict,
    stale,
    states,
)


def _run(run_dir: Path, intervals: list[Interval] | None = None) -> list[Interval]:
    """A run directory holding the results and intervals tables of a small scan."""
    scan = make_scan(log="fleet/robot 7.mcap", topic="/cam/left")
    ivs = scan.intervals if intervals is None else intervals
    write_parquet(results_frame(scan.results), run_dir / "results.parquet")
    write_parquet(intervals_frame(ivs), run_dir / "intervals.parquet")
    return scan.intervals


def test_interval_key_depends_on_log_camera_and_times_only() -> None:
    k = interval_key("a.mcap", "/cam", 10, 20)
    assert re.fullmatch(r"iv-[0-9a-f]{12}", k)
    assert k == interval_key("a.mcap", "/cam", 10, 20)
    others = {interval_key("b.mcap", "/cam", 10, 20), interval_key("a.mcap", "/cam2", 10, 20),
              interval_key("a.mcap", "/cam", 11, 20), interval_key("a.mcap", "/cam", 10, 21)}  # fmt: skip
    assert k not in others and len(others) == 4


def test_set_verdict_stores_who_when_and_note(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ivs = _run(tmp_path)
    monkeypatch.setenv("USER", "reviewer-ann")
    iv, review = set_verdict(tmp_path, 1, "accepted", note="  a parked\nbus,  benign ")
    assert review is not None and iv["id"] == 1
    assert review.by == "reviewer-ann" and review.note == "a parked bus, benign"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", review.at)
    assert review.key == interval_key(ivs[1].log, ivs[1].topic, ivs[1].start_ns, ivs[1].end_ns)
    data = json.loads((tmp_path / REVIEWS_FILE).read_text("utf-8"))
    assert data["version"] == 1 and data["reviews"][review.key]["verdict"] == "accepted"
    assert load_reviews(tmp_path) == {review.key: review}
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_set_verdict_by_stable_id_and_override_keeps_history(tmp_path: Path) -> None:
    _run(tmp_path)
    _, first = set_verdict(tmp_path, 0, "accepted", by="ann", at="2026-01-01T00:00:00Z")
    assert first is not None
    _, second = set_verdict(tmp_path, first.key, "confirmed", by="bob", at="2026-01-02T00:00:00Z")
    assert second is not None and second.verdict == "confirmed" and second.by == "bob"
    assert [(h["verdict"], h["by"]) for h in second.history] == [("accepted", "ann")]
    _, gone = set_verdict(tmp_path, first.key.removeprefix("iv-"), None)
    assert gone is None and load_reviews(tmp_path) == {}


@pytest.mark.parametrize("ref", ["99", "-1", "iv-000000000000", "nonsense"])
def test_set_verdict_on_unknown_interval_is_one_line_error(tmp_path: Path, ref: str) -> None:
    _run(tmp_path)
    with pytest.raises(ReviewError, match=r"no interval .* \(this run has intervals 0–1\)") as err:
        set_verdict(tmp_path, ref, "confirmed")
    assert "\n" not in str(err.value)
    assert not (tmp_path / REVIEWS_FILE).exists()


def test_set_verdict_outside_a_run_and_on_bad_verdict(tmp_path: Path) -> None:
    with pytest.raises(ReviewError, match="not a logscan run directory"):
        set_verdict(tmp_path, 0, "accepted")
    _run(tmp_path)
    with pytest.raises(ReviewError, match="unknown verdict 'maybe'"):
        set_verdict(tmp_path, 0, "maybe")  # type: ignore[arg-type]


def test_damaged_reviews_file_is_an_error_naming_it(tmp_path: Path) -> None:
    _run(tmp_path)
    (tmp_path / REVIEWS_FILE).write_text('{"reviews": {"iv-1": {"verdict": "fine"}}}')
    with pytest.raises(ReviewError, match=r"reviews\.json'.*verdict 'fine'"):
        load_reviews(tmp_path)
    (tmp_path / REVIEWS_FILE).write_text("{not json")
    with pytest.raises(ReviewError, match=r"cannot read the review verdicts"):
        set_verdict(tmp_path, 0, "accepted")
    assert (tmp_path / REVIEWS_FILE).read_text() == "{not json"  # nothing overwritten


def test_verdict_survives_a_rescan_that_keeps_the_interval(tmp_path: Path) -> None:
    ivs = _run(tmp_path)
    assert len(ivs) == 2
    set_verdict(tmp_path, 1, "accepted", by="ann")
    set_verdict(tmp_path, 0, "confirmed", by="ann")
    # the rescan finds a new interval first (every id shifts) and interval 0 now ends later
    t = ivs[0].start_ns - 2 * 10**9
    rescanned = [Interval(0, ivs[0].log, ivs[0].topic, t, t, 1, ("knn",), t, 2.0),
                 replace(ivs[0], id=1, end_ns=ivs[0].end_ns + 5 * 10**8), replace(ivs[1], id=2)]  # fmt: skip
    _run(tmp_path, rescanned)
    intervals, reviews = load_intervals(tmp_path), load_reviews(tmp_path)
    assert states(intervals, reviews) == ["open", "open", "accepted"]
    (old,) = stale(intervals, reviews)
    assert old.verdict == "confirmed" and old.interval_id == 0
    assert {r["id"] for r in review_queue(tmp_path)} == {0, 1}
    assert {r["id"]: r["state"] for r in review_queue(tmp_path, include_all=True)} == {
        0: "open",
        1: "open",
        2: "accepted",
    }


def test_concurrent_verdicts_are_all_kept(tmp_path: Path) -> None:
    scan = make_scan(n=40, anomalous=tuple(range(0, 40, 3)))
    write_parquet(results_frame(scan.results), tmp_path / "results.parquet")
    write_parquet(intervals_frame(scan.intervals), tmp_path / "intervals.parquet")
    n = len(scan.intervals)
    assert n >= 8
    threads = [
        threading.Thread(target=set_verdict, args=(tmp_path, i, "accepted")) for i in range(n)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(load_reviews(tmp_path)) == n


def test_review_queue_reasons_fall_back_to_llm_then_scores(tmp_path: Path) -> None:
    _run(tmp_path)
    rows = review_queue(tmp_path, include_all=True)
    assert rows and all(r["reasons"] for r in rows)
    peaks = [r["peak"] for r in rows]
    assert peaks == sorted(peaks, reverse=True)  # most anomalous first
