""" "How this was judged" shows each detector's held-out nominal scores beside its threshold
(issue 12): kept by the detector at fit, saved with it, carried in run.json, drawn as an SVG."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from browser_util import artifacts_dir, chromium, needs_chromium

from logscan.detectors.base import CALIBRATION_BINS
from logscan.detectors.mahalanobis import MahalanobisDetector
from logscan.outputs.html import write_report
from logscan.outputs.report_data import nominal_distributions, without_nominal
from logscan.outputs.tables import intervals_frame, results_frame

EVIL = '<img src=x onerror="alert(1)">'


def _fitted() -> MahalanobisDetector:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(120, 6))
    groups = [f"log{i // 20}" for i in range(120)]
    return MahalanobisDetector().fit(X, groups=groups)


def test_a_fitted_detector_keeps_its_held_out_scores_and_saves_their_histogram(
    tmp_path: Path,
) -> None:
    det = _fitted()
    cal = det.calibration_scores_
    assert det.offset_ == pytest.approx(float(np.quantile(cal, det.quantile)))
    s = det.calibration_summary()
    assert s is not None and s["n"] == cal.size == det.n_calibration_
    assert len(s["counts"]) == CALIBRATION_BINS and sum(s["counts"]) == cal.size
    assert (s["min"], s["max"], s["quantile"]) == (cal.min(), cal.max(), det.quantile)
    det.save(tmp_path / "m")
    assert MahalanobisDetector.load(tmp_path / "m").calibration_summary() == s


def _meta(summary: dict, threshold: float, name: str = "mahalanobis") -> dict:
    return {"detectors": {name: {"driving": {"threshold": threshold, "kind": "image",
                                             "fingerprint": "f" * 16, "nominal": summary}}}}  # fmt: skip


def test_the_histogram_is_drawn_with_the_threshold_and_not_listed_as_values(tmp_path: Path) -> None:
    det = _fitted()
    meta = _meta(det.calibration_summary(), det.offset_)
    (d,) = nominal_distributions(meta["detectors"])
    assert d["n"] == det.n_calibration_ and not d["outside"]
    assert 0 < d["tx"] < d["w"]
    assert len(d["bars"]) == sum(1 for c in det.calibration_summary()["counts"] if c)
    index = write_report(tmp_path, results_frame([]), intervals_frame([]), meta).read_text("utf-8")
    (svg,) = re.findall(
        r'<svg viewBox="0 0 280 64"[^>]*aria-label="mahalanobis \(driving\)[^"]*">(.*?)</svg>',
        index,
        re.S,
    )
    assert svg.count("<rect") == sum(1 for c in det.calibration_summary()["counts"] if c)
    assert 'class="threshold"' in svg
    assert f"{det.n_calibration_} held-out nominal scores" in index
    assert "counts" not in index  # the histogram is drawn, not dumped under "detectors"
    assert without_nominal(meta["detectors"])["mahalanobis"]["driving"].keys() == {
        "threshold",
        "kind",
        "fingerprint",
    }


def test_a_threshold_beyond_every_nominal_score_is_said_and_a_name_stays_text(
    tmp_path: Path,
) -> None:
    summary = {"n": 3, "min": 0.1, "max": 0.3, "quantile": 0.95, "counts": [1, 0, 2]}
    (d,) = nominal_distributions(_meta(summary, 0.9)["detectors"])
    assert d["outside"] == "above" and d["tx"] == d["w"]
    index = write_report(
        tmp_path, results_frame([]), intervals_frame([]), _meta(summary, -1.0, name=EVIL)
    ).read_text("utf-8")
    assert "below every one of them" in index
    assert EVIL not in index and "&lt;img src=x" in index
    # a run from before the histograms (no "nominal"), or a damaged entry: nothing drawn
    assert nominal_distributions({"embedding": {"driving": {"threshold": 0.1}}}) == []
    assert nominal_distributions({"embedding": "?"}) == [] == nominal_distributions(None)


@needs_chromium
@pytest.mark.browser
def test_the_distributions_render_in_chromium(tmp_path: Path) -> None:
    det = _fitted()
    index = write_report(
        tmp_path / "run", results_frame([]), intervals_frame([]),
        _meta(det.calibration_summary(), det.offset_),
    )  # fmt: skip
    dom, console = chromium(index.as_uri(), tmp_path, "--dump-dom")
    assert console == [], console
    assert 'class="dist"' in dom and "Nominal scores and thresholds" in dom
    shot = artifacts_dir(tmp_path) / "report-distributions.png"
    chromium(index.as_uri(), tmp_path, f"--screenshot={shot}")
    assert shot.stat().st_size > 5_000


def test_nominal_scores_all_equal_put_the_threshold_at_their_value(tmp_path: Path) -> None:
    summary = {"n": 17, "min": 0.0, "max": 0.0, "quantile": 0.95, "counts": [17] + [0] * 23}
    (d,) = nominal_distributions(_meta(summary, 0.0, name="embedding")["detectors"])
    assert d["tx"] == 0 and not d["outside"]
    index = write_report(
        tmp_path, results_frame([]), intervals_frame([]), _meta(summary, 0.0, name="embedding")
    ).read_text("utf-8")
    assert "17 held-out nominal scores, all 0; threshold 0" in index


def test_a_threshold_the_floor_set_says_so_and_gives_the_quantile(tmp_path: Path) -> None:
    from logscan.detectors import EmbeddingDetector
    from logscan.records import SceneDescription, SceneObject

    closed = [SceneDescription((SceneObject("car", "on the road"),), "t") for _ in range(20)]
    det = EmbeddingDetector().fit(closed, groups=[f"log{i % 4}" for i in range(20)])
    meta = _meta(det.calibration_summary(), det.offset_, name="embedding")
    (d,) = nominal_distributions(meta["detectors"])
    assert d["calibrated"] == 0.0 and d["threshold"] == 0.085
    index = write_report(tmp_path, results_frame([]), intervals_frame([]), meta).read_text("utf-8")
    assert "threshold 0.085 (the floor: two wordings of one thing are this far apart" in index
    assert "their 95 % quantile is 0)" in index
    plain = _fitted()  # no floor: the quantile is the threshold, said as before
    (p,) = nominal_distributions(_meta(plain.calibration_summary(), plain.offset_)["detectors"])
    assert p["calibrated"] is None
