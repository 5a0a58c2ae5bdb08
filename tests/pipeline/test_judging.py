"""The LLM step of one log (``pipeline.judging``): what is asked, what is counted."""

from __future__ import annotations

from types import SimpleNamespace

from logscan.pipeline.judging import judge_rows
from logscan.pipeline.records import LogTally, ScoredFrame
from logscan.records import SceneDescription, SceneObject


def _rows() -> list[ScoredFrame]:
    seen = SceneDescription((SceneObject("car", "parked"),), "annotations")
    unseen = SceneDescription((), "annotations", state="unmatched")
    return [
        ScoredFrame("/cam", t, f"d{t}", d, {}) for t, d in enumerate((seen, unseen, seen, unseen))
    ]


def _ctx(judges: bool, monitor: object = None) -> SimpleNamespace:
    return SimpleNamespace(judges=judges, cascade=None, llm_plan=None, monitor=lambda p: monitor)


def test_without_an_llm_nothing_is_asked_and_nothing_counted() -> None:
    tally = LogTally()
    got = judge_rows(_ctx(False), tally, "log", "driving", None, _rows())  # type: ignore[arg-type]
    assert got == [None] * 4 and tally.counts == {}


def test_an_unobserved_frame_is_never_asked_and_counts_as_skipped() -> None:
    # a profile without a monitor: the observed frames keep no verdict either, but only the
    # unobserved ones count as skipped for being unobserved
    tally = LogTally()
    got = judge_rows(_ctx(True), tally, "log", "driving", None, _rows())  # type: ignore[arg-type]
    assert got == [None] * 4 and tally.counts == {"llm_skipped_unobserved": 2}
