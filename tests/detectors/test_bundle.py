"""fit_bundle / DetectorBundle: cross-fitted thresholds, shared features, versioned save/load."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_IMAGE_SIZE

from logscan.detectors import DetectorBundle, fit_bundle, nominal_fingerprint
from logscan.detectors.bundle import calibration_split
from logscan.errors import DetectorError
from logscan.records import SceneDescription, SceneObject

CONFIG = {
    "mahalanobis": {"image_size": TEST_IMAGE_SIZE},
    "autoencoder": {"size": 32, "epochs": 5},
}


def _descs(n: int) -> list[SceneDescription]:
    words = ["car ahead", "truck parked", "pedestrian crossing", "stop sign", "traffic light"]
    return [
        SceneDescription((SceneObject(words[i % 5]), SceneObject(words[(i * 3 + 1) % 5])), "t")
        for i in range(n)
    ]


@pytest.fixture(scope="module")
def bundle(image_sets: dict[str, np.ndarray]) -> DetectorBundle:
    images = image_sets["train"]
    return fit_bundle(
        ["mahalanobis", "autoencoder", "embedding"],
        images=images,
        descriptions=_descs(len(images)),
        seed=0,
        config=CONFIG,
        image_groups=[f"log{i // 20}" for i in range(len(images))],
    )


def test_bundle_thresholds_come_from_held_out_scores(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray]
) -> None:
    det = bundle["mahalanobis"]
    images = image_sets["train"]
    cal = calibration_split(len(images), 0.25, [f"log{i // 20}" for i in range(len(images))])
    # The threshold is the 95 % quantile of the deployed model's scores on frames it never saw.
    assert det.offset_ == pytest.approx(np.quantile(bundle.score("mahalanobis", images[cal]), 0.95))
    assert bundle.offsets()["mahalanobis"] == det.offset_ == bundle.thresholds["mahalanobis"]
    assert bundle.info["mahalanobis"]["n_calibration"] == len(cal) == 20
    assert bundle.info["mahalanobis"]["n_nominal"] == len(images)
    # The kNN text detector is refitted on everything: every nominal phrase is known.
    assert bundle.info["embedding"]["refit_on_all"] is True
    assert bundle.score("embedding", _descs(len(images))).max() == pytest.approx(0.0, abs=1e-6)


def test_bundle_score_images_shares_features_and_matches_detectors(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray]
) -> None:
    probe = image_sets["ood"][:6]
    scores = bundle.score_images(probe)
    assert set(scores) == {"mahalanobis", "autoencoder"}
    np.testing.assert_allclose(scores["mahalanobis"], bundle.score("mahalanobis", probe), rtol=1e-9)
    np.testing.assert_array_equal(scores["autoencoder"], bundle.score("autoencoder", probe))
    only = bundle.score_images(list(probe), names=["autoencoder"])
    assert list(only) == ["autoencoder"]
    assert set(bundle.score_descriptions(_descs(3))) == {"embedding"}


def test_bundle_save_load_round_trip(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray], tmp_path: Path
) -> None:
    bundle.save(tmp_path / "b")
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert manifest["format_version"] == 1
    assert manifest["fingerprint"] == bundle.fingerprint
    assert {"logscan", "torch", "scikit-learn", "numpy"} <= set(manifest["versions"])
    assert manifest["detectors"]["mahalanobis"]["config"]["image_size"] == TEST_IMAGE_SIZE
    assert manifest["detectors"]["autoencoder"]["offset"] == bundle.offsets()["autoencoder"]
    assert manifest["detectors"]["mahalanobis"]["input_kind"] == "features"
    back = DetectorBundle.load(tmp_path / "b")
    assert back.offsets() == bundle.offsets() and back.fingerprint == bundle.fingerprint
    assert back.info["mahalanobis"]["n_calibration"] == 20
    probe = image_sets["ood"][:4]
    for name, scores in bundle.score_images(probe).items():
        np.testing.assert_array_equal(back.score_images(probe)[name], scores)
    np.testing.assert_array_equal(
        back.score("embedding", _descs(5)), bundle.score("embedding", _descs(5))
    )


def test_bundle_load_rejects_missing_or_future_manifest(tmp_path: Path) -> None:
    with pytest.raises(DetectorError, match="not a detector bundle"):
        DetectorBundle.load(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(DetectorError, match="bundle format 99"):
        DetectorBundle.load(tmp_path)


def test_nominal_fingerprint_tracks_data(image_sets: dict[str, np.ndarray]) -> None:
    imgs = image_sets["train"][:5]
    a = nominal_fingerprint(imgs, _descs(5))
    assert a == nominal_fingerprint(list(imgs), _descs(5))
    changed = imgs.copy()
    changed[0, 0, 0, 0] ^= 1
    assert nominal_fingerprint(changed, _descs(5)) != a
    assert nominal_fingerprint(imgs, _descs(4)) != a


def test_fit_bundle_errors_name_the_cause(image_sets: dict[str, np.ndarray]) -> None:
    with pytest.raises(DetectorError, match="unknown detector 'nope'"):
        fit_bundle(["nope"], images=image_sets["train"], descriptions=None)
    with pytest.raises(DetectorError, match="needs nominal descriptions"):
        fit_bundle(["embedding"], images=image_sets["train"], descriptions=None)
    with pytest.raises(DetectorError, match="needs nominal images"):
        fit_bundle(["autoencoder"], images=None, descriptions=_descs(3))


def test_calibration_split_keeps_groups_whole() -> None:
    groups = ["a"] * 4 + ["b"] * 3 + ["c"] * 5 + ["d"] * 2 + ["e"] * 4
    cal = calibration_split(len(groups), 0.25, groups)
    held = {groups[i] for i in cal}
    assert held and all((groups[j] in held) == (j in cal) for j in range(len(groups)))
    blocks = calibration_split(40, 0.25, None)
    assert 8 <= len(blocks) <= 12 and blocks.min() < 10 and blocks.max() >= 30


def test_bundle_flags_reproduce_score_above_threshold(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray]
) -> None:
    probe = np.concatenate([image_sets["held_out"][:10], image_sets["ood"][:6]])
    scores = bundle.score_images(probe)
    scores.update(bundle.score_descriptions(_descs(16)))
    flags = bundle.flags(scores)
    offsets = bundle.offsets()
    for name, s in scores.items():
        np.testing.assert_array_equal(flags[name], s > offsets[name])
        np.testing.assert_array_equal(bundle.decision(name, s), s - offsets[name])
    assert flags["mahalanobis"][10:].all() and not flags["mahalanobis"][:10].all()
    # Ties at the threshold and NaN (a frame a detector could not score) never flag.
    thr = offsets["embedding"]
    assert bundle.flag(
        "embedding", np.array([thr, np.nextafter(thr, np.inf), np.nan])
    ).tolist() == [
        False,
        True,
        False,
    ]
    assert bundle.names("image") == ["mahalanobis", "autoencoder"]
    assert bundle.kind("embedding") == "text" and bundle.input_kind("mahalanobis") == "features"


def test_bundle_explains_flagged_frames_by_name(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray]
) -> None:
    probe = image_sets["ood"][:3]
    for name in ("mahalanobis", "autoencoder"):
        reasons = bundle.explain(name, probe, [0, 2])
        assert len(reasons) == 2 and all(r and r[0].detector == name for r in reasons)
        assert "x the threshold" in reasons[0][0].text
    heat = bundle.explain("autoencoder", probe, [1])[0][0].heatmap
    assert heat is not None and heat.dtype == np.uint8 and heat.max() == 255


def test_bundle_explain_reuses_the_scores_backbone_pass(
    bundle: DetectorBundle, image_sets: dict[str, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    from logscan.detectors import features as features_mod

    probe = list(image_sets["ood"][:5])
    passes: list[int] = []
    extract = features_mod.FeatureExtractor.extract

    def counted(self: features_mod.FeatureExtractor, images: object) -> object:
        passes.append(len(images))  # type: ignore[arg-type]
        return extract(self, images)  # type: ignore[arg-type]

    monkeypatch.setattr(features_mod.FeatureExtractor, "extract", counted)
    memo: dict = {}
    scores = bundle.score_images(probe, features=memo)
    assert passes == [5]
    reasons = bundle.explain("mahalanobis", probe, [1, 3], features=memo)
    # No second backbone pass, and each reason carries exactly the score the frame got
    # (a pass over the subset alone batches differently and can move features by ~1e-5).
    assert passes == [5]
    assert [r[0].score for r in reasons] == [scores["mahalanobis"][1], scores["mahalanobis"][3]]
    # Without the dict the features are computed again (the probe can fail).
    bundle.explain("mahalanobis", probe, [1])
    assert passes == [5, 5]


def test_fit_bundle_quantile_and_detector_tables(image_sets: dict[str, np.ndarray]) -> None:
    images = image_sets["train"][:24]
    a = fit_bundle(["autoencoder"], images=images, descriptions=None, config=CONFIG, quantile=0.5)
    b = fit_bundle(
        ["autoencoder"],
        images=images,
        descriptions=None,
        config={"autoencoder": {**CONFIG["autoencoder"], "quantile": 0.9}},
        quantile=0.5,
    )
    assert a["autoencoder"].quantile == 0.5 and b["autoencoder"].quantile == 0.9
    assert a.info["autoencoder"]["quantile"] == 0.5
    assert a.offsets()["autoencoder"] < b.offsets()["autoencoder"]
    with pytest.raises(DetectorError, match=r"unknown option.*'sise'"):
        fit_bundle(
            ["autoencoder"], images=images, descriptions=None, config={"autoencoder": {"sise": 3}}
        )


def test_bundle_saved_before_the_offset_rename_still_loads(tmp_path: Path) -> None:
    bundle = fit_bundle(["embedding"], images=None, descriptions=_descs(12), quantile=0.9)
    bundle.save(tmp_path / "b")
    # Rewrite the files as the code before the scikit-learn contract wrote them.
    det_json = tmp_path / "b" / "embedding" / "detector.json"
    meta = json.loads(det_json.read_text())
    meta["threshold"] = meta.pop("offset")
    meta["quantile"] = meta["config"].pop("quantile")
    del meta["config"]["calibration_fraction"], meta["input_kind"], meta["n_calibration"]
    det_json.write_text(json.dumps(meta))
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    entry = manifest["detectors"]["embedding"]
    entry["threshold"] = entry.pop("offset")
    del entry["input_kind"]
    (tmp_path / "b" / "manifest.json").write_text(json.dumps(manifest))
    back = DetectorBundle.load(tmp_path / "b")
    assert back.offsets() == bundle.offsets() and back["embedding"].quantile == 0.9
    assert "threshold" not in back.info["embedding"]
    probe = _descs(5)
    np.testing.assert_array_equal(back.score("embedding", probe), bundle.score("embedding", probe))
