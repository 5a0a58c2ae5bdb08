"""Which detectors a nominal set can fit: text detectors need observed descriptions."""

from __future__ import annotations

import numpy as np

from logscan.config import load_config
from logscan.models import MIN_NOMINAL_DESCRIPTIONS, NominalData, fitted_names
from logscan.records import SceneDescription, SceneObject


def _data(n_images: int, n_descriptions: int, profile: str = "driving") -> NominalData:
    images = [np.zeros((8, 8, 3), np.uint8)] * n_images
    descs = [SceneDescription((SceneObject("car"),), "annotations")] * n_descriptions
    return NominalData(
        profile, images, descs, ["a"] * n_images, ["a"], "fp", ["a"] * n_descriptions
    )


def test_camera_only_nominal_set_fits_image_detectors_and_says_so_once() -> None:
    cfg = load_config(None, {"scan.detectors": ["embedding", "mahalanobis"]})
    names, note = fitted_names(cfg, _data(40, 0))
    assert names == ["mahalanobis"]
    assert (
        note is not None and "embedding" in note and "not fitted" in note and "0 described" in note
    )


def test_enough_observed_descriptions_fit_every_detector() -> None:
    cfg = load_config(None, {"scan.detectors": ["embedding", "mahalanobis"]})
    assert fitted_names(cfg, _data(40, MIN_NOMINAL_DESCRIPTIONS)) == (
        ["embedding", "mahalanobis"],
        None,
    )


def test_a_profile_with_only_text_detectors_fits_nothing_on_images_alone() -> None:
    cfg = load_config(None, {"scan.detectors": ["embedding"]})
    names, note = fitted_names(cfg, _data(40, 2, "manipulation"))
    assert names == [] and note is not None
