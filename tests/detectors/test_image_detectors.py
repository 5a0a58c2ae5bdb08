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
from logscan.detectors.features import FeatureDetector
from logscan.errors import DetectorError

FACTORIES: dict[str, Callable[[int], BaseDetector]] = {
    "mahalanobis": lambda seed: MahalanobisDetector(image_size=TEST_IMAGE_SIZE, seed=seed),
    "scod": lambda seed: ScodDetector(image_size=TEST_IMAGE_SIZE, epochs=150, seed=seed),
    "autoencoder": lambda seed: AutoencoderDetector(size=32, epochs=12, seed=seed),
}
NAMES = sorted(FACTORIES)


def _fit(
    det: BaseDetector, images: dict[str, np.ndarray], feats: dict[str, Any], part: str = "train"
) -> BaseDetector:
    if isinstance(det, FeatureDetector):
        return det.fit_features(feats[part])
    return det.fit(images[part])


def _score(
    det: BaseDetector, images: dict[str, np.ndarray], feats: dict[str, Any], part: str
) -> np.ndarray:
    if isinstance(det, FeatureDetector):
        return det.score_features(feats[part])
    return det.score(images[part])


@pytest.fixture(scope="module")
def fitted(
    image_sets: dict[str, np.ndarray], feature_sets: dict[str, Any]
) -> dict[str, BaseDetector]:
    return {n: _fit(FACTORIES[n](0), image_sets, feature_sets) for n in NAMES}


def test_registry_names_every_image_detector() -> None:
    assert set(NAMES) <= set(DETECTORS)
    assert all(DETECTORS[n].kind == "image" for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_detector_separates_out_of_distribution_frames(
    name: str,
    fitted: dict[str, BaseDetector],
    image_sets: dict[str, np.ndarray],
    feature_sets: dict[str, Any],
) -> None:
    det = fitted[name]
    nominal = _score(det, image_sets, feature_sets, "held_out")
    ood = _score(det, image_sets, feature_sets, "ood")
    assert nominal.dtype == np.float64 and nominal.shape == (len(image_sets["held_out"]),)
    auc = roc_auc_score(np.r_[np.zeros(len(nominal)), np.ones(len(ood))], np.r_[nominal, ood])
    assert auc > 0.9, f"{name}: AUROC {auc:.3f}"
    det.calibrate(nominal)
    assert det.flag(ood).mean() >= 0.7


@pytest.mark.parametrize("name", NAMES)
def test_detector_save_load_gives_identical_scores(
    name: str,
    fitted: dict[str, BaseDetector],
    image_sets: dict[str, np.ndarray],
    feature_sets: dict[str, Any],
    tmp_path: Path,
) -> None:
    det = fitted[name]
    det.calibrate(_score(det, image_sets, feature_sets, "held_out"))
    det.save(tmp_path / name)
    back = type(det).load(tmp_path / name)
    np.testing.assert_array_equal(
        _score(back, image_sets, feature_sets, "ood"), _score(det, image_sets, feature_sets, "ood")
    )
    assert back.threshold_ == det.threshold_
    assert back.get_config() == det.get_config()


@pytest.mark.parametrize("name", NAMES)
def test_detector_fit_is_deterministic_with_seed(
    name: str,
    fitted: dict[str, BaseDetector],
    image_sets: dict[str, np.ndarray],
    feature_sets: dict[str, Any],
) -> None:
    again = _fit(FACTORIES[name](0), image_sets, feature_sets)
    np.testing.assert_array_equal(
        _score(again, image_sets, feature_sets, "ood"),
        _score(fitted[name], image_sets, feature_sets, "ood"),
    )


@pytest.mark.parametrize("name", NAMES)
def test_detector_unfitted_use_raises(name: str, image_sets: dict[str, np.ndarray]) -> None:
    det = FACTORIES[name](0)
    with pytest.raises(DetectorError, match="not fitted"):
        det.score(image_sets["ood"][:2])
    with pytest.raises(DetectorError, match="not calibrated"):
        det.flag(np.zeros(3))


@pytest.mark.parametrize("name", ["mahalanobis", "scod"])
def test_detector_threshold_gives_about_5pct_false_positives(name: str) -> None:
    det = FACTORIES[name](0)
    assert isinstance(det, FeatureDetector)
    det.fit_features(gaussian_features(400, 0))
    det.calibrate(det.score_features(gaussian_features(1000, 1)))
    fpr = det.flag(det.score_features(gaussian_features(2000, 2))).mean()
    assert 0.03 <= fpr <= 0.07, f"{name}: FPR {fpr:.3f} on unseen nominal"


def test_autoencoder_threshold_on_held_out_frames(
    image_sets: dict[str, np.ndarray], fitted: dict[str, BaseDetector]
) -> None:
    det = fitted["autoencoder"]
    held = det.score(image_sets["held_out"])
    det.calibrate(held[:20])
    assert det.flag(held[20:]).mean() <= 0.2


def test_mahalanobis_fit_on_frames_equals_fit_on_features(
    image_sets: dict[str, np.ndarray], feature_sets: dict[str, Any], fitted: dict[str, BaseDetector]
) -> None:
    det = MahalanobisDetector(image_size=TEST_IMAGE_SIZE).fit(image_sets["train"])
    np.testing.assert_allclose(
        det.score(image_sets["ood"]),
        fitted["mahalanobis"].score_features(feature_sets["ood"]),
        rtol=1e-6,
    )


def test_image_detector_rejects_float_frames(fitted: dict[str, BaseDetector]) -> None:
    with pytest.raises(DetectorError, match="uint8 RGB"):
        fitted["autoencoder"].score(np.zeros((2, 16, 16, 3), dtype=np.float32))


def test_load_rejects_other_detector_directory(
    fitted: dict[str, BaseDetector], tmp_path: Path
) -> None:
    fitted["mahalanobis"].calibrate(np.arange(10.0))
    fitted["mahalanobis"].save(tmp_path / "m")
    with pytest.raises(DetectorError, match="holds detector 'mahalanobis'"):
        ScodDetector.load(tmp_path / "m")
