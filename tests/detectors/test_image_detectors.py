"""The detector contract, parametrised over every image detector, on real Lite0 features."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import TEST_IMAGE_SIZE, gaussian_features
from sklearn.metrics import roc_auc_score

from logscan.detectors import DETECTORS, AutoencoderDetector, MahalanobisDetector, ScodDetector
from logscan.detectors.base import BaseDetector
from logscan.detectors.features import BackboneFeatures
from logscan.errors import DetectorError

FACTORIES: dict[str, Callable[[int], BaseDetector]] = {
    "mahalanobis": lambda seed: MahalanobisDetector(image_size=TEST_IMAGE_SIZE, seed=seed),
    "scod": lambda seed: ScodDetector(image_size=TEST_IMAGE_SIZE, epochs=150, seed=seed),
    "autoencoder": lambda seed: AutoencoderDetector(size=32, epochs=12, seed=seed),
}
NAMES = sorted(FACTORIES)


def _input(
    det: BaseDetector, images: dict[str, np.ndarray], feats: dict[str, Any], part: str
) -> Any:
    """The part of the data in the kind the detector declares."""
    return feats[part] if det.input_kind == "features" else images[part]


def _fit(
    det: BaseDetector, images: dict[str, np.ndarray], feats: dict[str, Any], part: str = "fit"
) -> BaseDetector:
    return det.fit(_input(det, images, feats, part))


def _score(
    det: BaseDetector, images: dict[str, np.ndarray], feats: dict[str, Any], part: str
) -> np.ndarray:
    return det.score_samples(_input(det, images, feats, part))


@pytest.fixture(scope="module")
def imgs(image_sets: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``fit``: 80 nominal frames (fit holds 20 of them out to set the offset); ``nominal``:
    20 unseen nominal frames; ``ood``: out-of-distribution frames."""
    held = image_sets["held_out"]
    return {
        "fit": np.concatenate([image_sets["train"], held[:20]]),
        "nominal": held[20:],
        "ood": image_sets["ood"],
    }


@pytest.fixture(scope="module")
def fts(feature_sets: dict[str, Any]) -> dict[str, BackboneFeatures]:
    """Lite0 features of the same parts as :func:`imgs`."""
    train, held = feature_sets["train"], feature_sets["held_out"]
    assert isinstance(train, BackboneFeatures) and isinstance(held, BackboneFeatures)
    assert train.logits is not None and held.logits is not None
    fit = BackboneFeatures(
        np.concatenate([train.pooled, held.pooled[:20]]),
        np.concatenate([train.logits, held.logits[:20]]),
    )
    return {"fit": fit, "nominal": held.take(np.arange(20, 40)), "ood": feature_sets["ood"]}


@pytest.fixture(scope="module")
def fitted(imgs: dict[str, np.ndarray], fts: dict[str, Any]) -> dict[str, BaseDetector]:
    return {n: _fit(FACTORIES[n](0), imgs, fts) for n in NAMES}


def test_registry_names_every_image_detector() -> None:
    assert set(NAMES) <= set(DETECTORS)
    assert all(DETECTORS[n].kind == "image" for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_detector_separates_out_of_distribution_frames(
    name: str,
    fitted: dict[str, BaseDetector],
    imgs: dict[str, np.ndarray],
    fts: dict[str, Any],
) -> None:
    det = fitted[name]
    nominal = _score(det, imgs, fts, "nominal")
    ood = _score(det, imgs, fts, "ood")
    assert nominal.dtype == np.float64 and nominal.shape == (len(imgs["nominal"]),)
    auc = roc_auc_score(np.r_[np.zeros(len(nominal)), np.ones(len(ood))], np.r_[nominal, ood])
    assert auc > 0.9, f"{name}: AUROC {auc:.3f}"
    # At the 95 % point of unseen nominal frames most OOD frames are above (the others ~1).
    # SCOD is the weakest here, and its share moves with ~1e-5 of feature noise, which
    # changes how its small head trains: 0.50 with the backbone on torch in batches of 32,
    # 0.35 in batches of 8, 0.40 on ONNX Runtime (measured; chance is 0.05). The offset fit
    # from the frames held out of the training data flags few unseen nominal ones.
    assert (ood > np.quantile(nominal, 0.95)).mean() >= (0.3 if name == "scod" else 0.5)
    assert (det.decide(nominal) > 0).mean() <= 0.2


@pytest.mark.parametrize("name", NAMES)
def test_detector_save_load_gives_identical_scores(
    name: str,
    fitted: dict[str, BaseDetector],
    imgs: dict[str, np.ndarray],
    fts: dict[str, Any],
    tmp_path: Path,
) -> None:
    det = fitted[name]
    det.save(tmp_path / name)
    back = type(det).load(tmp_path / name)
    np.testing.assert_array_equal(_score(back, imgs, fts, "ood"), _score(det, imgs, fts, "ood"))
    assert back.offset_ == det.offset_ and back.n_calibration_ == det.n_calibration_
    assert back.get_config() == det.get_config()


@pytest.mark.parametrize("name", NAMES)
def test_detector_fit_is_deterministic_with_seed(
    name: str,
    fitted: dict[str, BaseDetector],
    imgs: dict[str, np.ndarray],
    fts: dict[str, Any],
) -> None:
    again = _fit(FACTORIES[name](0), imgs, fts)
    np.testing.assert_array_equal(
        _score(again, imgs, fts, "ood"),
        _score(fitted[name], imgs, fts, "ood"),
    )


@pytest.mark.parametrize("name", NAMES)
def test_detector_unfitted_use_raises(name: str, imgs: dict[str, np.ndarray]) -> None:
    det = FACTORIES[name](0)
    with pytest.raises(DetectorError, match="not fitted"):
        det.score_samples(imgs["ood"][:2])
    with pytest.raises(DetectorError, match="not fitted"):
        det.decision_function(imgs["ood"][:2])
    with pytest.raises(DetectorError, match="not fitted"):
        det.decide(np.zeros(3))


@pytest.mark.parametrize("name", ["mahalanobis", "scod"])
def test_detector_threshold_gives_about_5pct_false_positives(name: str) -> None:
    # fit holds out a quarter (350 samples) to set the offset at their 95 % quantile.
    det = FACTORIES[name](0).fit(gaussian_features(1400, 0))
    assert det.n_calibration_ == 350
    fpr = (det.decision_function(gaussian_features(2000, 2)) > 0).mean()
    assert 0.025 <= fpr <= 0.075, f"{name}: FPR {fpr:.3f} on unseen nominal"


def test_autoencoder_threshold_on_held_out_frames(
    imgs: dict[str, np.ndarray], fitted: dict[str, BaseDetector]
) -> None:
    det = fitted["autoencoder"]
    assert (det.decision_function(imgs["nominal"]) > 0).mean() <= 0.2


def test_mahalanobis_fit_on_frames_equals_fit_on_features(
    imgs: dict[str, np.ndarray], fts: dict[str, Any], fitted: dict[str, BaseDetector]
) -> None:
    det = MahalanobisDetector(image_size=TEST_IMAGE_SIZE)
    det.fit(det.features(imgs["fit"]))
    np.testing.assert_allclose(
        det.score_samples(det.features(imgs["ood"])),
        fitted["mahalanobis"].score_samples(fts["ood"]),
        rtol=1e-6,
    )
    # Frames are not features: the detector says what it takes instead of guessing.
    with pytest.raises(DetectorError, match="takes backbone features"):
        det.score_samples(imgs["ood"])
    raw = fts["ood"]
    assert isinstance(raw, BackboneFeatures)
    np.testing.assert_array_equal(
        fitted["mahalanobis"].score_samples(raw.pooled),
        fitted["mahalanobis"].score_samples(BackboneFeatures(raw.pooled, None)),
    )


def test_image_detector_rejects_float_frames(fitted: dict[str, BaseDetector]) -> None:
    with pytest.raises(DetectorError, match="uint8 RGB"):
        fitted["autoencoder"].score_samples(np.zeros((2, 16, 16, 3), dtype=np.float32))


def test_load_rejects_other_detector_directory(
    fitted: dict[str, BaseDetector], tmp_path: Path
) -> None:
    fitted["mahalanobis"].save(tmp_path / "m")
    with pytest.raises(DetectorError, match="holds detector 'mahalanobis'"):
        ScodDetector.load(tmp_path / "m")


def test_autoencoder_reason_has_heat_map_and_region_of_largest_error(
    fitted: dict[str, BaseDetector], imgs: dict[str, np.ndarray]
) -> None:
    det = fitted["autoencoder"]
    assert isinstance(det, AutoencoderDetector)
    frame = imgs["nominal"][0].copy()
    frame[50:70, 98:126] = (255, 0, 255)  # a saturated patch the nominal roads never show
    (reasons,) = det.explain(frame[None])
    r = reasons[0]
    # a coarse grid over the whole frame (the frame's aspect), 255 at its largest error
    assert r.heatmap is not None and r.heatmap.dtype == np.uint8
    gh, gw = r.heatmap.shape
    assert max(gh, gw) <= 32 and gw / gh == pytest.approx(frame.shape[1] / frame.shape[0], rel=0.1)
    assert r.heatmap.max() == 255
    assert r.score == pytest.approx(float(det.score_samples(frame[None])[0]), rel=1e-6)
    # The named region (one cell of a 4 x 4 grid) holds the patch.
    assert r.box == (96.0, 48.0, 128.0, 72.0)
    assert "x the threshold" in r.text and "(96, 48)-(128, 72)" in r.text
    ky, kx = gh / frame.shape[0], gw / frame.shape[1]
    patch = r.heatmap[int(50 * ky) : int(70 * ky) + 1, int(98 * kx) : int(126 * kx) + 1]
    assert patch.mean() > 3 * r.heatmap.mean()
    hot = np.unravel_index(int(np.argmax(r.heatmap)), r.heatmap.shape)
    assert 40 * ky <= hot[0] <= 80 * ky and 88 * kx <= hot[1] <= 136 * kx


@pytest.mark.parametrize("name", ["mahalanobis", "scod"])
def test_feature_detector_reason_gives_score_in_multiples_of_threshold(
    name: str, fitted: dict[str, BaseDetector], fts: dict[str, Any]
) -> None:
    det = fitted[name]
    ood = fts["ood"]
    flagged = np.flatnonzero(det.decision_function(ood) > 0)
    assert flagged.size
    reasons = det.explain(ood, flagged[:3])
    score = float(det.score_samples(ood)[flagged[0]])
    assert reasons[0][0].text == (
        f"{name}: score {score:.4g} = {score / det.offset_:.2f}x the threshold {det.offset_:.4g}"
    )
