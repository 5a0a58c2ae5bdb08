"""AUROC, AUPRC and ROC points against scikit-learn; operating points from the flags."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import STEP, S, concat, steps
from sklearn.metrics import average_precision_score, roc_auc_score
from sklearn.metrics import roc_curve as sk_roc_curve

from logscan.evaluate import GroundTruth, LogTruth, evaluate
from logscan.evaluate.curves import MAX_CURVE_POINTS, auroc, average_precision, roc_curve


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_auroc_matches_sklearn_with_ties(seed: int) -> None:
    rng = np.random.default_rng(seed)
    y = rng.random(300) < 0.3
    s = np.round(rng.normal(size=300) + y * 0.8, 1)  # rounding makes many ties
    assert auroc(y, s) == pytest.approx(roc_auc_score(y, s), abs=1e-12)
    assert average_precision(y, s) == pytest.approx(average_precision_score(y, s), abs=1e-12)


def test_roc_curve_points_match_sklearn() -> None:
    rng = np.random.default_rng(7)
    y = rng.random(50) < 0.5
    s = rng.integers(0, 10, 50).astype(float)
    fpr, tpr, thr = roc_curve(y, s)
    sk_fpr, sk_tpr, sk_thr = sk_roc_curve(y, s, drop_intermediate=False)
    np.testing.assert_allclose(fpr, sk_fpr)
    np.testing.assert_allclose(tpr, sk_tpr)
    np.testing.assert_allclose(thr[1:], sk_thr[1:])


def test_auroc_hand_computed_and_one_class_is_none() -> None:
    y = np.array([True, False, True, False])
    s = np.array([0.9, 0.8, 0.7, 0.1])  # pairs ranked right: (0.9>0.8,0.1), (0.7>0.1) = 3 of 4
    assert auroc(y, s) == pytest.approx(0.75)
    assert average_precision(y, s) == pytest.approx((1.0 + 2 / 3) / 2)
    assert auroc(np.ones(3, dtype=bool), s[:3]) is None
    assert average_precision(np.zeros(3, dtype=bool), s[:3]) is None


def test_threshold_free_driving_operating_point_and_auroc() -> None:
    t = np.arange(6, dtype=np.int64) * STEP
    scores = np.array([0.1, 0.9, 0.6, 0.2, 0.4, 0.7])
    flags = scores > 0.5  # threshold 0.5: flags steps 1, 2, 5
    rel = "d/anomalous_stop_sign_01.mcap"
    truth = GroundTruth({rel: LogTruth(rel, "driving", "anomalous_stop_sign", ((STEP, 2 * STEP),))})
    res = evaluate(steps(rel, t, {"m": flags}, {"m": scores}), truth)
    (curve,) = res.curves
    labels = np.array([False, True, True, False, False, False])
    assert (curve.positives, curve.negatives) == (2, 4)
    assert curve.auroc == pytest.approx(roc_auc_score(labels, scores))
    assert curve.auprc == pytest.approx(average_precision_score(labels, scores))
    assert (curve.op_tpr, curve.op_fpr, curve.threshold) == (1.0, 0.25, 0.5)
    assert curve.fpr[0] == 0.0 and curve.fpr[-1] == 1.0 and curve.tpr[-1] == 1.0


def test_threshold_free_manipulation_uses_episode_max() -> None:
    t = np.arange(3, dtype=np.int64) * STEP
    per_episode = {"semantic_distractor": [0.2, 0.8, 0.1], "neutral_distractor": [0.3, 0.1, 0.1],
                   "baseline": [0.1, 0.1, 0.9]}  # fmt: skip
    frames, logs = [], {}
    for variant, sc in per_episode.items():
        rel = f"m/{variant}_01.mcap"
        frames.append(steps(rel, t, {"ae": [x > 0.5 for x in sc]}, {"ae": sc}))
        logs[rel] = LogTruth(rel, "manipulation", variant)
    (curve,) = evaluate(concat(*frames), GroundTruth(logs)).curves
    assert curve.unit == "episode" and (curve.positives, curve.negatives) == (1, 2)
    assert curve.auroc == pytest.approx(
        roc_auc_score([0, 1, 0], [0.9, 0.8, 0.3])
    )  # baseline, semantic, neutral
    assert (curve.op_tpr, curve.op_fpr) == (1.0, 0.5)


def test_threshold_free_thins_long_curves_but_keeps_exact_auroc() -> None:
    rng = np.random.default_rng(3)
    n = 3000
    t = np.arange(n, dtype=np.int64) * STEP
    s = rng.random(n)
    iv = ((100 * S, 400 * S),)
    res = evaluate(steps("d/x_01.mcap", t, {"m": s > 0.9}, {"m": s}),
                   GroundTruth({"d/x_01.mcap": LogTruth("d/x_01.mcap", "driving", "x", iv)}))  # fmt: skip
    (curve,) = res.curves
    labels = (t >= iv[0][0]) & (t <= iv[0][1])
    assert len(curve.fpr) <= MAX_CURVE_POINTS
    assert curve.auroc == pytest.approx(roc_auc_score(labels, s), abs=1e-12)
