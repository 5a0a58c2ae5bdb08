"""logscan.fuse: one score/threshold ratio for votes and peaks, one LLM-as-detector rule."""

from __future__ import annotations

import math

import numpy as np

from logscan.fuse import (
    LLM_DETECTOR,
    LLM_THRESHOLD,
    effective_scores,
    fuse_frames,
    llm_score,
    ratio,
    ratios,
)
from logscan.outputs.tables import frame_scores
from logscan.records import DetectorScore, FrameResult, Verdict


def test_ratio_is_one_at_the_threshold_and_grows_with_the_score_for_any_sign() -> None:
    for thr in (2.0, 0.0, -3.0):
        assert math.isclose(ratio(thr, thr), 1.0)
        assert ratio(thr + 1.0, thr) > 1.0 > ratio(thr - 1.0, thr)
    np.testing.assert_allclose(ratios(np.array([-4.0, -2.0, np.nan]), -3.0), [0.0, 2.0, np.nan])
    assert ratios(np.array([3.0]), 2.0)[0] == ratio(3.0, 2.0) == 1.5


def test_weighted_vote_of_a_negative_threshold_detector_is_not_inverted() -> None:
    # a log-likelihood style detector: threshold -3, the anomalous frame scores -1 (past it)
    scores = [{"nll": -1.0}, {"nll": -5.0}]
    _, flags = fuse_frames(
        scores, [False, False], [None, None], {"nll": -3.0}, fused=["nll"], mode="weighted"
    )
    assert flags == [True, False]  # the quotient -1/-3 would have voted it below 0.5


def test_weighted_fusion_of_one_detector_reproduces_its_flag() -> None:
    scores = [{"d": s} for s in (0.5, 1.5, 2.5)]
    _, flags = fuse_frames(
        scores, [False] * 3, [None] * 3, {"d": 1.0}, fused=["d"], mode="weighted"
    )
    assert flags == [False, True, True]


def test_llm_rule_is_shared_by_intervals_and_tables() -> None:
    v = Verdict(label="anomaly", score=0.9, backend="b", model="m")
    r = FrameResult(
        "l", "/c", 1, "d", None, scores=(DetectorScore("x", 1.0, 0.5, True),), verdict=v
    )
    got = effective_scores(r)
    assert got[-1] == llm_score(v) == DetectorScore(LLM_DETECTOR, 0.9, LLM_THRESHOLD, True)
    assert frame_scores(r) == list(got)
    own = FrameResult("l", "/c", 1, "d", None, scores=(DetectorScore("llm", 0.1, 0.5, False),),
                      verdict=v)  # fmt: skip
    assert effective_scores(own) == own.scores  # a logged llm score wins


def test_one_ratio_rule_for_fusion_intervals_the_report_and_reasons() -> None:
    from logscan.detectors.base import ratio_text
    from logscan.fuse import ratio, ratios
    from logscan.outputs.report_data import ratio as report_ratio
    from logscan.scores import threshold_ratio

    assert report_ratio is threshold_ratio
    for thr in (0.5, -2.0, 0.0):
        arr = ratios(np.array([0.25, 1.0, np.nan]), thr)
        assert (
            [ratio(s, thr) for s in (0.25, 1.0)]
            == arr[:2].tolist()
            == [threshold_ratio(s, thr) for s in (0.25, 1.0)]
        )
        assert np.isnan(arr[2])
    assert ratio(0.25, 0.5) == 0.5 and ratio(-1.0, -2.0) == 2.0
    assert "= 0.50x the threshold" in ratio_text(0.25, 0.5)
