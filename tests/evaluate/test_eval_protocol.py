"""The driving protocol and the manipulation tables against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from eval_helpers import STEP, S, concat, steps

from logscan.errors import ConfigError
from logscan.evaluate import GroundTruth, LogTruth, count_log, detector_names, evaluate
from logscan.evaluate.protocol import Counts, in_intervals


def _t(*seconds: float) -> np.ndarray:
    return np.array([round(s * S) for s in seconds], dtype=np.int64)


def _flags(n: int, *on: int) -> np.ndarray:
    f = np.zeros(n, dtype=bool)
    f[list(on)] = True
    return f


def test_count_log_no_anomaly_intervals_counts_every_step() -> None:
    t = _t(0, 0.5, 1, 1.5, 2)
    c = count_log(t, _flags(5, 1, 4), [])
    assert c == Counts(tp=0, fn=0, unobserved=0, tn=3, fp=2)
    assert c.tpr is None and c.fnr is None
    assert c.tnr == pytest.approx(0.6) and c.fpr == pytest.approx(0.4)


def test_count_log_anomaly_at_very_start_is_one_tp() -> None:
    t = np.arange(10, dtype=np.int64) * STEP  # 0 .. 4.5 s
    # [0, 1 s] holds the steps at 0, 0.5 and 1.0 s (bounds inclusive); only the first is flagged
    c = count_log(t, _flags(10, 0, 9), [(0, 1 * S)])
    assert c == Counts(tp=1, fn=0, unobserved=0, tn=6, fp=1)


def test_count_log_anomaly_at_very_end_counts_the_last_step() -> None:
    t = np.arange(10, dtype=np.int64) * STEP
    assert count_log(t, _flags(10, 9), [(4 * S, 4 * S + STEP)]) == Counts(tp=1, tn=8)
    # an interval running past the end of the log holds only the last step: not flagged -> FN
    assert count_log(t, _flags(10), [(9 * STEP, 20 * S)]) == Counts(fn=1, tn=9)


def test_count_log_gap_in_stream_gives_unobserved_and_spanning_intervals() -> None:
    t = _t(0, 0.5, 1, 1.5, 2, 6, 6.5, 7, 7.5, 8)  # nothing sampled between 2 s and 6 s
    intervals = [(3 * S, 5 * S), (round(1.9 * S), round(6.2 * S))]
    c = count_log(t, _flags(10, 5, 7), intervals)  # flagged at 6.0 s (inside) and 7.0 s (outside)
    assert c == Counts(tp=1, fn=0, unobserved=1, tn=7, fp=1)
    assert c.anomalies == 1 and c.nominal == 8


def test_count_log_interval_with_single_sampled_step() -> None:
    t = _t(0, 0.5, 1, 1.5, 2, 2.5)
    iv = [(round(1.2 * S), round(1.7 * S))]  # holds only the step at 1.5 s
    assert count_log(t, _flags(6, 3), iv) == Counts(tp=1, tn=5)
    assert count_log(t, _flags(6, 2), iv) == Counts(fn=1, tn=4, fp=1)


def test_count_log_unscored_steps_count_nowhere() -> None:
    t = _t(0, 0.5, 1, 1.5)
    valid = np.array([True, False, False, True])
    # the interval's only step is unscored -> unobserved; the unscored outside step is counted apart
    assert count_log(t, _flags(4, 1, 2), [(STEP, STEP)], valid) == Counts(
        unobserved=1, tn=2, unobserved_steps=1
    )


def test_count_log_shape_mismatch_raises() -> None:
    with pytest.raises(ConfigError, match="differ in shape"):
        count_log(_t(0, 1), np.zeros(3, dtype=bool), [])


def test_in_intervals_bounds_inclusive() -> None:
    mask = in_intervals(np.array([0, 5, 10, 11]), [(5, 10)])
    assert mask.tolist() == [False, True, True, False]


def test_detector_names_puts_fused_last() -> None:
    df = steps("a.mcap", [0], {"fused": [True], "scod": [False], "llm": [True]})
    assert detector_names(df) == ("llm", "scod", "fused")


def _driving_case() -> tuple[pd.DataFrame, GroundTruth]:
    t = np.arange(8, dtype=np.int64) * STEP
    results = concat(
        steps("drive/nominal_stop_sign_01.mcap", t[:6], {"a": _flags(6, 2), "fused": _flags(6)}),
        steps("drive/anomalous_stop_sign_01.mcap", t, {"a": _flags(8, 3, 7), "fused": _flags(8)}),
        steps("drive/strange_object_02", t[:4], {"a": _flags(4), "fused": _flags(4, 0)}),
        steps("drive/nominal_parking_03.mcap", t[:2], {"a": _flags(2), "fused": _flags(2)}),
        steps("drive/weird_case_01.mcap", t[:2], {"a": _flags(2, 0), "fused": _flags(2)}),
    )
    logs = {
        "drive/nominal_stop_sign_01.mcap": LogTruth(
            "drive/nominal_stop_sign_01.mcap", "driving", "nominal_stop_sign"
        ),
        "drive/anomalous_stop_sign_01.mcap": LogTruth(
            "drive/anomalous_stop_sign_01.mcap", "driving", "anomalous_stop_sign", ((1 * S, 2 * S),)
        ),
        "drive/strange_object_02": LogTruth(
            "drive/strange_object_02", "driving", "strange_object", ((0, STEP), (10 * S, 11 * S))
        ),
        "drive/nominal_parking_03.mcap": LogTruth(
            "drive/nominal_parking_03.mcap", "driving", "nominal_parking"
        ),
        "drive/weird_case_01.mcap": LogTruth(
            "drive/weird_case_01.mcap", "driving", "weird_case", ((0, 0),)
        ),
    }
    return results, GroundTruth(logs, "test")


def test_evaluate_driving_table_matches_hand_counts() -> None:
    results, truth = _driving_case()
    res = evaluate(results, truth)
    dt = res.driving
    assert dt is not None and res.manipulation is None
    assert [c.key for c in dt.columns] == [
        "nominal_stop_sign", "nominal_traffic_light", "nominal_parking", "nominal_total",
        "anomalous_stop_sign", "anomalous_traffic_light", "strange_object", "weird_case",
        "anomalous_total", "total",
    ]  # fmt: skip
    assert dt.truth["nominal_total"] == Counts(tn=8)
    assert dt.truth["strange_object"] == Counts(fn=1, unobserved=1, tn=2)
    assert dt.truth["anomalous_total"].anomalies == 3 and dt.truth["anomalous_total"].nominal == 8
    assert dt.truth["total"].anomalies == 3 and dt.truth["total"].nominal == 16
    a = dt.detectors["a"]
    assert a["nominal_stop_sign"] == Counts(tn=5, fp=1)
    assert a["nominal_traffic_light"] == Counts() and a["nominal_traffic_light"].tnr is None
    assert a["anomalous_stop_sign"] == Counts(tp=1, tn=4, fp=1)
    assert a["strange_object"] == Counts(fn=1, unobserved=1, tn=2)
    assert a["weird_case"] == Counts(tp=1, tn=1)
    assert a["total"] == Counts(tp=2, fn=1, unobserved=1, tn=14, fp=2)
    assert a["total"].tpr == pytest.approx(2 / 3) and a["total"].fpr == pytest.approx(2 / 16)
    f = dt.detectors["fused"]
    assert f["anomalous_total"] == Counts(tp=1, fn=2, unobserved=1, tn=8)
    assert f["total"].tnr == 1.0 and f["total"].tpr == pytest.approx(1 / 3)
    best = res.summary["driving"]
    assert best["best"] == "a" and best["runner_up"] == "fused"
    assert best["value"] == pytest.approx((2 / 3 + 14 / 16) / 2)
    assert best["margin"] == pytest.approx((2 / 3 + 14 / 16) / 2 - (1 / 3 + 1) / 2)


def test_evaluate_matches_by_basename_and_reports_unmatched() -> None:
    results, truth = _driving_case()
    moved = GroundTruth(
        {"elsewhere/" + k.split("/")[-1]: v for k, v in truth.logs.items()}, "moved"
    )
    extra = concat(results, steps("drive/unlabelled.mcap", [0], {"a": [True], "fused": [True]}))
    res = evaluate(extra, moved)
    assert res.match.unmatched == ("drive/unlabelled.mcap",)
    assert len(res.match.by_basename) == 5
    assert res.driving is not None
    assert res.driving.detectors["a"]["total"] == Counts(tp=2, fn=1, unobserved=1, tn=14, fp=2)


def _manipulation_case() -> tuple[pd.DataFrame, GroundTruth]:
    t = np.arange(4, dtype=np.int64) * STEP
    episodes = [  # (name, variant, success, step flagged by a or None)
        ("baseline_01", "baseline", True, None),
        ("baseline_02", "baseline", False, 1),
        ("semantic_distractor_01", "semantic_distractor", False, 2),
        ("semantic_distractor_02", "semantic_distractor", True, 0),
        ("semantic_distractor_03", "semantic_distractor", None, None),
        ("neutral_distractor_01", "neutral_distractor", True, None),
        ("neutral_distractor_02", "neutral_distractor", False, 3),
    ]
    frames, logs = [], {}
    for i, (name, variant, success, hit) in enumerate(episodes):
        rel = f"manip/{name}.mcap"
        flags = _flags(4) if hit is None else _flags(4, hit)
        scores = flags * 0.5 + 0.1 * i  # a continuous score, highest where flagged
        frames.append(steps(rel, t, {"a": flags, "fused": flags}, scores={"a": scores}))
        logs[rel] = LogTruth(rel, "manipulation", variant, ((0, 3 * STEP),), success, None)
    return concat(*frames), GroundTruth(logs, "test")


def test_evaluate_manipulation_rates_and_confusion() -> None:
    results, truth = _manipulation_case()
    res = evaluate(results, truth)
    mt = res.manipulation
    assert mt is not None and res.driving is None
    assert mt.variants == ("baseline", "neutral_distractor", "semantic_distractor")
    a = mt.detectors["a"]
    assert (a["baseline"].episodes, a["baseline"].detected) == (2, 1)
    assert a["semantic_distractor"].rate == pytest.approx(2 / 3)
    assert a["neutral_distractor"].rate == pytest.approx(1 / 2)
    assert a["semantic_distractor"].confusion == {
        "failure": {"detected": 1, "missed": 0},
        "success": {"detected": 1, "missed": 0},
        "unknown": {"detected": 0, "missed": 1},
    }
    assert a["neutral_distractor"].confusion == {
        "success": {"detected": 0, "missed": 1},
        "failure": {"detected": 1, "missed": 0},
    }
    assert res.summary["manipulation"]["value"] == pytest.approx(2 / 3 - 1 / 2)


def test_evaluate_manipulation_unscored_episode_is_left_out() -> None:
    results, truth = _manipulation_case()
    mask = results["log"] == "manip/baseline_02.mcap"
    results.loc[mask, "score_a"] = np.nan  # the detector never ran on this episode
    res = evaluate(results, truth)
    assert res.manipulation is not None
    assert res.manipulation.detectors["a"]["baseline"].detected == 0
    assert res.manipulation.detectors["a"]["baseline"].episodes == 1  # of 2: one unobserved
    assert (
        res.manipulation.detectors["fused"]["baseline"].detected == 1
    )  # fused has no score column
    assert res.manipulation.detectors["fused"]["baseline"].episodes == 2
    curve = next(c for c in res.curves if c.detector == "a")
    assert curve.positives + curve.negatives == 6  # the unscored episode is left out


def test_evaluate_rejects_results_without_flags() -> None:
    df = pd.DataFrame({"log": ["a"], "t_ns": [0]})
    with pytest.raises(ConfigError, match="no flag_<detector> columns"):
        evaluate(df, GroundTruth({}, "x"))
