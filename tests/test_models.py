"""Which detectors a nominal set can fit: text detectors need observed descriptions."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from logscan.config import load_config
from logscan.models import MIN_NOMINAL_DESCRIPTIONS, NominalData, fitted_names
from logscan.records import SceneDescription, SceneObject

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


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


def test_nominal_fingerprint_changes_with_a_detectors_behaviour_version(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A cached bundle is not reused once a detector's scores of the same config changed."""
    from logscan import versions
    from logscan.models import collect_nominal

    (tmp_path / "nominal").mkdir()
    shutil.copy(SAMPLES / "nominal" / "drive_stop_sign_01.mcap", tmp_path / "nominal")
    cfg = load_config(None)
    before = collect_nominal(cfg, tmp_path / "nominal", "driving").fingerprint
    assert versions.detector_versions(["embedding", "autoencoder"]) == {
        "autoencoder": 2,
        "embedding": 7,
    }
    monkeypatch.setitem(versions.DETECTOR_BEHAVIOUR, "embedding", 8)
    assert versions.detector_versions(["embedding", "scod", "nope"]) == {"embedding": 8, "scod": 2}
    assert versions.detector_versions(["nope"]) == {}
    assert collect_nominal(cfg, tmp_path / "nominal", "driving").fingerprint != before


@pytest.mark.parametrize(
    ("by", "expect"),
    [("log", "{path}"), ("camera", "{path}#/camera/front/image/compressed"), ("none", "")],
)
def test_calibration_groups_decide_what_is_held_out_whole(
    by: str, expect: str, tmp_path: Path
) -> None:
    """``[detect] calibration_groups``: whole logs (default), each camera of each log, or
    none (contiguous blocks); a non-default choice is part of the bundle's fingerprint."""
    from logscan.models import collect_nominal

    (tmp_path / "nominal").mkdir()
    src = SAMPLES / "nominal" / "drive_stop_sign_01.mcap"
    shutil.copy(src, tmp_path / "nominal")
    path = tmp_path / "nominal" / src.name
    data = collect_nominal(
        load_config(None, {"detect.calibration_groups": by}), tmp_path / "nominal", "driving"
    )
    assert set(data.groups) == {expect.format(path=path)}
    assert set(data.description_groups) <= set(data.groups)
    default = collect_nominal(load_config(None), tmp_path / "nominal", "driving").fingerprint
    assert (data.fingerprint == default) == (by == "log")


def test_the_nominal_digest_covers_the_motion_the_detectors_read_not_only_the_text() -> None:
    """A bundle fitted on other motion verdicts (a new relations version, the same phrases)
    must not be taken from the model cache."""
    import hashlib

    import numpy as np

    from logscan.models import NominalSamples
    from logscan.records import Frame, SceneDescription, SceneObject

    frame = Frame("log", "/cam", 0, np.zeros((8, 8, 3), np.uint8), "d0")

    def digest(motion: dict[str, str]) -> str:
        samples = NominalSamples(hashlib.sha256())
        person = SceneObject("person", "in the lane", (1.0, 1.0, 4.0, 7.0), 0.9, motion)
        samples.add([frame], [SceneDescription((person,), "relations")], "log")
        return str(samples.digest.hexdigest())

    standing = digest({"motion": "static", "static_s": "5.0", "lane": "ego lane"})
    assert standing != digest({"motion": "moving", "moving_s": "5.0", "lane": "ego lane"})
    assert standing != digest({"motion": "static", "static_s": "0.5", "lane": "ego lane"})
    assert standing == digest({"motion": "static", "static_s": "5.0", "lane": "ego lane"})
