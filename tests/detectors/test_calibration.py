"""Calibration that transfers across phrasing styles, and the background vocabulary."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logscan.detectors import EmbeddingDetector
from logscan.detectors.embedding_background import background_groups, background_phrases
from logscan.errors import DetectorError
from logscan.records import SceneDescription, SceneObject

# Three "logs" of one street in three phrasing styles (test vocabulary only).
STYLES = {
    "labels": [("car", ""), ("tree", ""), ("lamp post", ""), ("traffic light", "")],
    "short": [("car", "ahead in the lane"), ("tree", "by the road"), ("lamp post", "at the kerb"),
              ("traffic light", "above the road")],
    "long": [("silver hatchback driving ahead", ""), ("tall street tree on the verge", ""),
             ("grey street lamp on a pole", ""), ("traffic signal over the junction", "")],
}  # fmt: skip


def _log(style: str, n: int = 8) -> list[SceneDescription]:
    objs = STYLES[style]
    return [
        SceneDescription(tuple(SceneObject(*objs[(i + j) % len(objs)]) for j in range(3)), "t")
        for i in range(n)
    ]


def _fleet() -> tuple[list[SceneDescription], list[str]]:
    descs, groups = [], []
    for style in STYLES:
        d = _log(style)
        descs += d
        groups += [style] * len(d)
    return descs, groups


def test_shipped_background_names_its_sources_and_groups() -> None:
    groups = background_groups("driving")
    assert set(groups) == {"road_users", "traffic_control", "street_furniture"}
    phrases = set(background_phrases("driving"))
    assert {"mailbox", "mailbox by the road", "traffic light above the road", "bus"} <= phrases
    assert "traffic sign" in phrases  # "traffic sign (front)" is cleaned
    # nuScenes' detection classes, underscores read as spaces
    assert {"traffic cone by the road", "construction vehicle", "barrier"} <= phrases
    from importlib import resources

    text = resources.files("logscan.detectors").joinpath("vocabulary/background.toml").read_text()
    assert "nuScenes" in text and "Caesar et al." in text  # the source is named
    # animals and off-road vehicles are not ordinary near the ego lane
    assert not any(p.split()[0] in ("cow", "boat", "airplane", "elephant") for p in phrases)
    assert background_groups("manipulation") == {}


def test_background_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bg.toml"
    bad.write_text("[driving.x]\nplacements = ['']\n")
    with pytest.raises(DetectorError, match="lists no classes"):
        background_phrases("driving", str(bad))
    with pytest.raises(DetectorError, match="cannot read"):
        background_phrases("driving", str(tmp_path / "missing.toml"))


def test_cross_calibration_pools_every_log_scored_by_the_others() -> None:
    descs, groups = _fleet()
    det = EmbeddingDetector(background="none", calibration="cross").fit(descs, groups=groups)
    assert det.n_calibration_ == len(descs)
    assert det.offset_ == pytest.approx(float(np.quantile(det.calibration_scores_, 0.95)))
    # each style is unseen once: the threshold reflects phrasing differences, not ~0
    hold = EmbeddingDetector(background="none", calibration="holdout").fit(descs, groups=groups)
    assert det.offset_ >= hold.offset_ > 0


def _one_style_fleet() -> tuple[list[SceneDescription], list[str]]:
    descs = [d for _ in range(4) for d in _log("short")]
    return descs, [f"log{i // 8}" for i in range(len(descs))]


def test_background_makes_an_unseen_ordinary_class_not_novel_but_keeps_odd_places() -> None:
    descs, groups = _one_style_fleet()
    plain = EmbeddingDetector(background="none").fit(descs, groups=groups)
    bg = EmbeddingDetector().fit(descs, groups=groups)
    mailbox = [SceneDescription((SceneObject("mailbox", "by the road"),), "t")]
    cow = [SceneDescription((SceneObject("cow", "in the ego lane"),), "t")]
    assert bg.score_samples(mailbox)[0] < plain.score_samples(mailbox)[0]
    assert bg.decision_function(mailbox)[0] <= 0
    assert bg.decision_function(cow)[0] > 0
    # nominal data wins: a phrase the nominal logs hold scores exactly as without background,
    # and a class they hold is judged by their places only (no "traffic light by the road")
    known = [SceneDescription((SceneObject("tree", "by the road"),), "t")]
    assert bg.score_samples(known)[0] == plain.score_samples(known)[0] == 0.0
    assert not any(t.startswith("traffic light") for t in bg.background_texts_)
    light = [SceneDescription((SceneObject("traffic light", "by the road"),), "t")]
    assert bg.score_samples(light)[0] == plain.score_samples(light)[0] > 0


def test_background_and_calibration_survive_save_and_load(tmp_path: Path) -> None:
    descs, groups = _fleet()
    det = EmbeddingDetector(calibration="cross").fit(descs, groups=groups)
    det.save(tmp_path / "emb")
    back = EmbeddingDetector.load(tmp_path / "emb")
    probe = [SceneDescription((SceneObject("mailbox", "by the road"), SceneObject("cow")), "t")]
    assert back.offset_ == det.offset_
    np.testing.assert_array_equal(back.score_samples(probe), det.score_samples(probe))
    np.testing.assert_array_equal(back.calibration_scores_, det.calibration_scores_)


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"calibration": "median"}, "calibration"), ({"background_margin": "x"}, "background_margin")],
)
def test_embedding_rejects_bad_calibration_options(kw: dict, match: str) -> None:
    with pytest.raises(DetectorError, match=match):
        EmbeddingDetector(**kw)


def test_novelty_threshold_has_a_floor_at_the_wording_noise_and_target_mode_has_none() -> None:
    from logscan.detectors.embedding import THRESHOLD_FLOOR

    closed = [  # a closed vocabulary: every held-out phrase was seen, the quantile is 0
        SceneDescription(
            (SceneObject("car", "on the road"), SceneObject("tree", "by the road")), "t"
        )
        for _ in range(40)
    ]
    groups = [f"log{i % 4}" for i in range(40)]
    det = EmbeddingDetector().fit(closed, groups=groups)
    assert det.calibrated_threshold_ == 0.0 and det.offset_ == THRESHOLD_FLOOR == 0.085
    summary = det.calibration_summary()
    assert summary is not None and summary["calibrated"] == 0.0 and summary["floor"] == 0.085
    reworded = [SceneDescription((SceneObject("the car", "on the road"),), "t")]
    assert 0 < det.score_samples(reworded)[0] < det.offset_  # wording, not meaning
    cow = [SceneDescription((SceneObject("cow", "on the road"),), "t")]
    assert det.decision_function(cow)[0] > 0
    off = EmbeddingDetector(threshold_floor=0.0).fit(closed, groups=groups)
    assert off.offset_ == 0.0 and off.decision_function(reworded)[0] > 0
    ctx = {"block_color": "red", "bowl_color": "blue"}
    task = [
        SceneDescription((SceneObject("red block"), SceneObject("blue bowl")), "t", context=ctx)
        for _ in range(12)
    ]
    manip = EmbeddingDetector().fit(task, groups=[f"e{i % 3}" for i in range(12)])
    assert manip.offset_ == manip.calibrated_threshold_ == 0.0  # target scores: no floor
    with pytest.raises(DetectorError, match="threshold_floor"):
        EmbeddingDetector(threshold_floor=1.5)
