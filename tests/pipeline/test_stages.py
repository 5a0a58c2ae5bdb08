"""cached_map, the Stage protocol's one cache policy; the cascade policy; LogStats addition."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from logscan.cache import Cache
from logscan.pipeline.records import LogResult, LogStats
from logscan.pipeline.stages import Cascade, cached_map
from logscan.records import FrameResult, Interval


@dataclass
class Squares:
    """A toy stage: n -> n*n, stored under one key per item (two for ``pair``)."""

    namespace: str = "toy"
    pair: bool = False
    calls: list[list[int]] = field(default_factory=list)

    @property
    def fingerprint(self) -> str:
        return "sq-v1"

    def keys(self, item: int) -> tuple[str, ...] | None:
        if item < 0:
            return None
        return (f"{item}", f"{item}b") if self.pair else (f"{item}",)

    def compute(self, items: Sequence[int]) -> list[int]:
        self.calls.append(list(items))
        return [i * i for i in items]

    def encode(self, out: int) -> tuple[bytes, ...]:
        return tuple(json.dumps(out).encode() for _ in range(2 if self.pair else 1))

    def decode(self, values: Sequence[bytes]) -> int:
        return int(json.loads(values[0]))


def test_cached_map_computes_misses_once_and_reads_hits_back() -> None:
    cache, stage = Cache(None), Squares()
    out, count = cached_map(stage, [3, 1, 3], cache)
    assert out == [9, 1, 9] and count.computed == 3 and count.hits == 0
    out, count = cached_map(stage, [1, 2, 3], cache)
    assert out == [1, 4, 9] and stage.calls[-1] == [2]
    assert count.computed == 1 and count.hits == 2


def test_cached_map_counts_per_key_and_recomputes_a_partial_hit() -> None:
    cache, stage = Cache(None), Squares(pair=True)
    cached_map(stage, [5], cache)
    cache.clear("toy")
    cache.put("toy", "5", b"25")  # one of the item's two keys only
    out, count = cached_map(stage, [5], cache)
    assert out == [25] and stage.calls[-1] == [5]
    assert count.computed == 2 and count.hits == 0


def test_cached_map_never_caches_items_without_keys() -> None:
    cache, stage = Cache(None), Squares()
    for _ in range(2):
        out, count = cached_map(stage, [-2, 4], cache)
    assert out == [4, 16] and stage.calls[-1] == [-2]
    assert count.computed == 1 and count.hits == 1
    assert {s.namespace: s.entries for s in cache.stats()} == {"toy": 1}


def test_cached_map_of_nothing_computes_nothing() -> None:
    stage = Squares()
    assert cached_map(stage, [], Cache(None))[0] == [] and stage.calls == []


@dataclass
class Det:
    offset_: float
    kind: str


def test_cascade_asks_about_unscored_past_threshold_and_near_text_scores() -> None:
    dets = {"img": Det(1.0, "image"), "txt": Det(1.0, "text")}
    c = Cascade(margin=0.8)
    assert c.worth_asking({"img": np.nan, "txt": 0.1}, dets)  # type: ignore[arg-type]
    assert c.worth_asking({"img": 1.5, "txt": 0.1}, dets)  # type: ignore[arg-type]
    assert c.worth_asking({"img": 0.1, "txt": 0.85}, dets)  # type: ignore[arg-type]
    assert not c.worth_asking({"img": 0.85, "txt": 0.5}, dets)  # type: ignore[arg-type]


def test_log_stats_add_up_counters_lines_and_models() -> None:
    a = LogStats(frames=3, llm_requests=2, warnings=("a: w",), llm_models=frozenset({"x:m"}))
    b = LogStats(frames=4, llm_retried=1, notes=("b: n",), llm_models=frozenset({"y:m"}))
    c = LogStats(llm_breaker="http://h: down")
    s = a + b + c + LogStats(llm_breaker="later")
    assert s.frames == 7 and s.llm_requests == 2 and s.llm_retried == 1
    assert s.warnings == ("a: w",) and s.notes == ("b: n",)
    assert s.llm_models == {"x:m", "y:m"} and s.llm_breaker == "http://h: down"
    assert sum([a, b], LogStats()) == a + b
    assert "llm_skipped_by_breaker" in LogStats.counter_names()
    assert "warnings" not in LogStats.counter_names()


def test_log_result_shifts_interval_ids() -> None:
    r = FrameResult("l", "/c", 1, "d", None, interval_id=0)
    iv = Interval(0, "l", "/c", 1, 1, 1, ("x",), 1, 2.0)
    res = LogResult("l", "driving", (r, FrameResult("l", "/c", 2, "e", None)), (iv,), LogStats())
    moved = res.shifted(5)
    assert [x.interval_id for x in moved.results] == [5, None]
    assert moved.intervals[0].id == 5 and res.shifted(0) is res


def test_stats_reject_foreign_addition() -> None:
    with pytest.raises(TypeError):
        LogStats() + 1  # type: ignore[operator]


def test_scan_summary_lays_out_every_summed_counter_once_in_its_published_order() -> None:
    from logscan.pipeline.records import LogOutcome
    from logscan.pipeline.run import ScanSummary

    assert sorted(ScanSummary.TOTALS) == sorted([*LogStats.counter_names(), "llm_breaker"])
    a = LogOutcome("a", None, "boom", LogStats(frames=3, llm_requests=2, warnings=("w",)))
    b = LogOutcome("b", None, None, LogStats(frames=4, llm_breaker="h: down"), "empty log", "e")
    s = ScanSummary.of([a, b], logs=2, warnings=["w", "run"], notes=["n"], wall_s=1.23456)
    d = s.as_dict()
    head = ["logs", "logs_scanned", "logs_skipped", "logs_failed", "logs_skipped_by_reason"]
    assert list(d)[:5] == head
    assert list(d)[5 : 5 + len(ScanSummary.TOTALS)] == list(ScanSummary.TOTALS)
    assert list(d)[5 + len(ScanSummary.TOTALS) :] == [
        "logs_reused",
        "logs_rescanned",
        "logs_removed",
        "errors",
        "warnings",
        "notes",
        "wall_s",
    ]
    assert (d["frames"], d["llm_requests"], d["llm_breaker"], s.llm_breaker) == (
        7,
        2,
        "h: down",
        "h: down",
    )
    assert (d["logs_failed"], d["logs_skipped"], d["logs_skipped_by_reason"]) == (
        1,
        1,
        {"empty log": 1},
    )
    assert d["errors"] == ["a: boom"] and d["warnings"] == ["w", "run"] and d["wall_s"] == 1.235


def test_descriptions_from_logged_perception_are_cached_by_the_logs_content(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A rescan with other detectors describes no frame again; a changed log describes anew."""
    import shutil

    from coverage_logs import CAMERA, write_ros2_drive

    from logscan.describe import context_for, describer_from_config
    from logscan.logs import SamplingPolicy, open_log
    from logscan.pipeline.stages import DescribeStage
    from logscan.sections import DescribeConfig

    bag = write_ros2_drive(tmp_path / "bag", seconds=4.0, perception_until_s=4.0)
    cache = Cache(tmp_path / "c.sqlite")
    describer = describer_from_config(DescribeConfig())
    assert not describer.needs_images

    def describe(path):  # type: ignore[no-untyped-def]
        with open_log(path) as lg:
            stage = DescribeStage(describer, context_for(lg, describer, lg.info))
            frames = list(SamplingPolicy().frames(lg, CAMERA))
            return cached_map(stage, frames, cache)

    first, n1 = describe(bag)
    again, n2 = describe(bag)
    assert n1.computed == len(first) > 0 and n2.computed == 0
    assert [d.objects for d in again] == [d.objects for d in first]
    other = tmp_path / "other"  # the same frames, perception that stops after 1 s
    write_ros2_drive(other, seconds=4.0, perception_until_s=1.0)
    changed, n3 = describe(other)
    assert n3.computed == len(changed)  # another log: nothing taken from the first
    shutil.rmtree(bag)
    write_ros2_drive(bag, seconds=4.0, perception_until_s=1.0)  # the same path, new content
    rewritten, n4 = describe(bag)
    assert n4.computed == len(rewritten)
    assert [d.state for d in rewritten] == [d.state for d in changed] != [d.state for d in first]
