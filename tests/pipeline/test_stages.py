"""LogStats addition; the describe stage's cache keys (``pipeline.stages``)."""

from __future__ import annotations

import pytest

from logscan.cache import Cache
from logscan.pipeline.cached import cached_map
from logscan.pipeline.records import LogResult, LogStats
from logscan.records import FrameResult, Interval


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
