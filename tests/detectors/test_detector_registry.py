"""The same contract over every entry of ``DETECTORS`` (a new detector gets these checks free).

Each entry is built through its ``from_config`` from a small config table and fed the
input its class declares (``input_kind``): frames, backbone features or descriptions.
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import frames, gaussian_features

from logscan.config import DEFAULT_PROFILES, PROFILES
from logscan.detectors import DETECTORS, Detector, get_detector
from logscan.detectors.base import BaseDetector
from logscan.detectors.calibration import calibration_split
from logscan.detectors.inputs import take
from logscan.errors import DetectorError
from logscan.records import Reason, SceneDescription, SceneObject
from logscan.sections import DetectConfig

#: Small settings so that the contract runs in seconds; an entry not listed runs on defaults.
SMALL: dict[str, dict[str, Any]] = {
    "autoencoder": {"size": 16, "epochs": 3},
    "scod": {"epochs": 30, "k": 5, "n_pca": 8},
    "mahalanobis": {"n_components": 8},
    # the contract's calibration is the held-out split (``cross`` holds out every log in turn)
    "combination": {"calibration": "holdout"},
    "state": {"calibration": "holdout"},
    "resemblance": {"calibration": "holdout"},
}
#: The contract's quantile: low enough that "about 1 - q above 0" means something on 12 samples.
Q = 0.8
N = 48
GROUPS = [f"log{i // 4}" for i in range(N)]
NAMES = sorted(DETECTORS)

_KNOWN = ["car parked", "truck ahead", "pedestrian on the sidewalk", "stop sign", "bus at the stop"]
_ODD = ["elephant on the road", "sailboat in the street", "piano on the crosswalk"]


def _descriptions(n: int, seed: int, odd: bool) -> list[SceneDescription]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        words = list(rng.choice(_KNOWN, size=2, replace=False))
        if odd:
            words.append(str(rng.choice(_ODD)))
        out.append(
            SceneDescription(tuple(SceneObject(w, box=(1.0, 2.0, 30.0, 40.0)) for w in words), "t")
        )
    return out


#: Pairs of familiar things, each seen often, that nominal frames show only as listed.
_PAIRS = [("police officer signalling stop", "red traffic light"), ("green traffic light", "bus")]


def _combinations(n: int, odd: bool) -> list[SceneDescription]:
    """Nominal: each pair as listed; odd: the pairs crossed (each thing familiar alone)."""
    out = []
    for i in range(n):
        a, b = _PAIRS[i % 2]
        if odd:
            a, b = _PAIRS[i % 2][0], _PAIRS[(i + 1) % 2][1]
        objs = (SceneObject(a, box=(1.0, 2.0, 30.0, 40.0)), SceneObject(b, box=(40, 2, 60, 40)))
        out.append(SceneDescription(objs, "t"))
    return out


def _states(n: int, odd: bool) -> list[SceneDescription]:
    """Nominal: cones stand still, people walk; odd: a cone walks, a person stands in the lane."""
    out = []
    for i in range(n):
        cone = "moving" if odd else "static"
        objs = (
            SceneObject(
                "traffic cone",
                box=(1.0, 2.0, 9.0, 20.0),
                attributes={"motion": cone, "lane": "right of the road"},
            ),
            SceneObject(
                "pedestrian",
                box=(20.0, 2.0, 29.0, 30.0),
                attributes={
                    "motion": "moving",
                    "lane": "ego lane" if i % 2 else "right of the road",
                },
            ),
        )
        out.append(SceneDescription(objs, "t"))
    return out


def _table_top(n: int, odd: bool) -> list[SceneDescription]:
    """Label-only table-top frames; odd ones also hold a colourless open container."""
    ctx = {
        "task": "put the red blocks in the green bowl",
        "block_color": "red",
        "bowl_color": "green",
    }
    out = []
    for i in range(n):
        labels = ["block", "block", "bowl", "bowl"] + (
            [["mug", "cup", "dish"][i % 3]] if odd else []
        )
        objs = tuple(
            SceneObject(w, box=(1.0 + 10 * k, 2.0, 9.0 + 10 * k, 9.0)) for k, w in enumerate(labels)
        )
        out.append(SceneDescription(objs, "t", ctx))
    return out


def _data(input_kind: str, odd: bool = False, n: int = N, name: str = "") -> Any:
    if input_kind == "images":
        return frames("tiles" if odd else "road", n, 21 if odd else 20)
    if input_kind == "features":
        return gaussian_features(n, 31 if odd else 30, shift=4.0 if odd else 0.0)
    if name == "combination":
        return _combinations(n, odd)
    if name == "state":
        return _states(n, odd)
    if name == "resemblance":
        return _table_top(n, odd)
    return _descriptions(n, 41 if odd else 40, odd)


def _section(name: str, table: dict[str, Any], **scalars: Any) -> DetectConfig:
    return DetectConfig(detectors={name: table}, **scalars)


def _build(name: str) -> BaseDetector:
    return DETECTORS[name].from_config(_section(name, SMALL.get(name, {}), quantile=Q), seed=0)


@pytest.fixture(scope="module")
def fitted() -> dict[str, BaseDetector]:
    out = {}
    for name in NAMES:
        det = _build(name)
        assert (
            det.fit(_data(det.input_kind, name=det.name), groups=GROUPS) is det
        )  # fit returns self
        out[name] = det
    return out


@pytest.mark.parametrize("name", NAMES)
def test_entry_declares_its_capabilities(name: str) -> None:
    cls = get_detector(name)
    assert cls.name == name
    assert cls.input_kind in ("images", "features", "descriptions")
    assert cls.kind == ("text" if cls.input_kind == "descriptions" else "image")
    assert cls.needs_backbone == (cls.input_kind == "features")
    assert cls.profiles and set(cls.profiles) <= set(PROFILES)
    assert isinstance(cls.refit_after_calibration, bool)


@pytest.mark.parametrize("name", NAMES)
def test_entry_from_config_checks_its_table(name: str) -> None:
    det = _build(name)
    assert det.quantile == Q and det.calibration_fraction == 0.25
    again = DETECTORS[name].from_config(_section(name, det.get_config()))
    assert again.get_config() == det.get_config()
    with pytest.raises(DetectorError, match=rf"detector '{name}': unknown option\(s\) 'nope'"):
        DETECTORS[name].from_config(_section(name, {"nope": 1}))
    with pytest.raises(DetectorError, match="quantile must be a number with 0 < q < 1"):
        DETECTORS[name].from_config(_section(name, {"quantile": 1.0}))
    # the section's quantile where the table sets none; the seed given where the table sets none
    assert DETECTORS[name].from_config(_section(name, {}, quantile=0.7)).quantile == 0.7
    opts = DETECTORS[name].Options()
    assert dataclasses.asdict(opts).keys() == set(det.get_config())


@pytest.mark.parametrize("name", NAMES)
def test_entry_refuses_to_score_before_fit(name: str) -> None:
    det = _build(name)
    X = _data(det.input_kind, n=6)
    for call in (det.score_samples, det.decision_function, det.explain):
        with pytest.raises(DetectorError, match=f"detector '{name}': not fitted"):
            call(X)
    with pytest.raises(DetectorError, match="not fitted"):
        det.save(Path("/nonexistent/never-written"))


@pytest.mark.parametrize("name", NAMES)
def test_entry_scores_and_decides(name: str, fitted: dict[str, BaseDetector]) -> None:
    det = fitted[name]
    assert isinstance(det, Detector)  # the protocol the bundle relies on, offset_ included
    X = _data(det.input_kind, odd=True, n=10, name=det.name)
    scores = det.score_samples(X)
    assert scores.shape == (10,) and scores.dtype == np.float64 and np.isfinite(scores).all()
    np.testing.assert_array_equal(det.decision_function(X), scores - det.offset_)
    np.testing.assert_array_equal(det.decide(scores) > 0, scores > det.offset_)


@pytest.mark.parametrize("name", NAMES)
def test_entry_offset_puts_about_1_minus_q_of_calibration_data_above_0(
    name: str, fitted: dict[str, BaseDetector]
) -> None:
    det = fitted[name]
    X = det._check_input(_data(det.input_kind, name=det.name))
    cal = calibration_split(N, det.calibration_fraction, GROUPS)
    assert det.n_calibration_ == len(cal) == 12
    above = float((det.decision_function(take(X, cal)) > 0).mean())
    if det.refit_after_calibration:
        # Refitted on everything: the held-out samples can only score lower now.
        assert above <= (1 - Q) + 1 / len(cal)
    else:
        assert abs(above - (1 - Q)) <= 1 / len(cal) + 1e-9, f"{name}: {above:.3f} above 0"


@pytest.mark.parametrize("name", NAMES)
def test_entry_explains_flagged_samples(name: str, fitted: dict[str, BaseDetector]) -> None:
    det = fitted[name]
    X = _data(det.input_kind, odd=True, n=10, name=det.name)
    flagged = np.flatnonzero(det.decision_function(X) > 0)
    assert flagged.size, f"{name}: nothing flagged among the odd samples"
    reasons = det.explain(X, flagged)
    assert len(reasons) == flagged.size
    for rs in reasons:
        assert rs and all(isinstance(r, Reason) and r.detector == name and r.text for r in rs)
        assert all(r.offset == det.offset_ and np.isfinite(r.score) for r in rs)
        assert max(r.score for r in rs) > det.offset_
        assert all(set(r.to_json()) >= {"detector", "text", "score", "offset"} for r in rs)


@pytest.mark.parametrize("name", NAMES)
def test_entry_save_load_and_pickle_round_trip(
    name: str, fitted: dict[str, BaseDetector], tmp_path: Path
) -> None:
    det = fitted[name]
    X = _data(det.input_kind, odd=True, n=8, name=det.name)
    det.save(tmp_path / name)
    for back in (type(det).load(tmp_path / name), pickle.loads(pickle.dumps(det))):
        np.testing.assert_array_equal(back.score_samples(X), det.score_samples(X))
        assert back.offset_ == det.offset_ and back.get_config() == det.get_config()


@pytest.mark.parametrize("name", NAMES)
def test_entry_rejects_another_input_kind(name: str, fitted: dict[str, BaseDetector]) -> None:
    det = fitted[name]
    wrong = "descriptions" if det.input_kind != "descriptions" else "images"
    with pytest.raises(DetectorError, match=f"detector '{name}'"):
        det.score_samples(_data(wrong, n=4))


def test_default_profiles_name_registered_detectors_that_support_them() -> None:
    for profile, cfg in DEFAULT_PROFILES.items():
        for name in cfg.detectors:
            assert profile in get_detector(name).profiles
    with pytest.raises(DetectorError, match="unknown detector 'nope'; known: autoencoder"):
        get_detector("nope")
