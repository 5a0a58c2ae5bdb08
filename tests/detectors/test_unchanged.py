"""Scores, thresholds and flags of every detector on fixed data, against values stored by the
code before the scikit-learn redesign (commit c76a403): the redesign changed no number.

``data/behaviour_v1.json`` was written by this module's :func:`behaviour` on that commit
(``LOGSCAN_WRITE_BEHAVIOUR=1 pytest tests/detectors/test_unchanged.py``); it is never rewritten
by a normal run. Only the bundle API that both versions share is used here.

Later changes of behaviour that were meant are switched off here by their own keys, so
the rest stays pinned: the manipulation bundle compares with its nominal colours only
(``colour_terms = []``; the basic colour terms are tested in ``test_embedding.py``), and the
image detectors run their backbone on torch, as the old code did (``runtime = "torch"``;
ONNX Runtime's features, about 1e-5 away, are checked in ``test_onnx_runtime.py``), and
the autoencoder trains at its old batch size and learning rate (``batch_size = 32``,
``lr = 2e-3``; the epochs were set here all along), and the embedding threshold has no
floor (``threshold_floor = 0``; the floor is tested in ``test_calibration.py``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import TEST_IMAGE_SIZE, frames

from logscan.detectors import fit_bundle
from logscan.records import SceneDescription, SceneObject

DATA = Path(__file__).parent / "data" / "behaviour_v1.json"
CONFIG = {
    "mahalanobis": {"image_size": TEST_IMAGE_SIZE, "runtime": "torch"},
    "scod": {"image_size": TEST_IMAGE_SIZE, "epochs": 120, "runtime": "torch"},
    "autoencoder": {"size": 32, "epochs": 6, "batch_size": 32, "lr": 2e-3},
    "embedding": {"threshold_floor": 0.0},
}
_NOMINAL = [
    ("car", "parked at the curb"), ("truck", "in the next lane"), ("pedestrian", "on the sidewalk"),
    ("stop sign", "at the intersection"), ("traffic light", "showing red"), ("bus", "at the stop"),
]  # fmt: skip
_ODD = [("elephant", "walking on the road"), ("stop sign", "painted on a billboard")]
_COLOURS = ["red", "green", "blue", "purple"]


def _drive(n: int, seed: int, odd: bool) -> list[SceneDescription]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        idx = rng.choice(len(_NOMINAL), size=int(rng.integers(1, 4)), replace=False)
        objs = [SceneObject(*_NOMINAL[i]) for i in idx]
        if odd and rng.random() < 0.5:
            objs.append(SceneObject(*_ODD[int(rng.integers(len(_ODD)))]))
        out.append(SceneDescription(tuple(objs), "test"))
    return out


def _manip(block: str, bowl: str, extra: SceneObject | None = None) -> SceneDescription:
    objs = [
        SceneObject(f"{block} block", attributes={"description": f"a small {block} cube"}),
        SceneObject(f"{bowl} bowl", attributes={"description": f"a round {bowl} bowl"}),
    ]
    if extra is not None:
        objs.append(extra)
    ctx = {
        "task": f"put the {block} block in the {bowl} bowl",
        "block_color": block,
        "bowl_color": bowl,
    }
    return SceneDescription(tuple(objs), "test", ctx)


def behaviour() -> dict[str, Any]:
    """Fit two bundles on fixed nominal data; their thresholds, probe scores and flags."""
    train = frames("road", 48, 10)
    probe_images = np.concatenate([frames("road", 16, 11), frames("tiles", 8, 12)])
    groups = [f"log{i // 12}" for i in range(len(train))]
    drive = fit_bundle(
        ["mahalanobis", "scod", "autoencoder", "embedding"],
        images=train,
        descriptions=_drive(48, 13, odd=False),
        seed=3,
        config=CONFIG,
        groups=groups,
        image_groups=groups,
    )
    scores = drive.score_images(probe_images)
    scores.update(drive.score_descriptions(_drive(24, 14, odd=True)))
    nominal = [_manip(b, w) for b in _COLOURS for w in _COLOURS if b != w]
    manip = fit_bundle(
        ["embedding"],
        images=None,
        descriptions=nominal,
        seed=0,
        config={"embedding": {"colour_terms": []}},
    )
    lookalike = SceneObject("toy brick", attributes={"description": "a small purple plastic cube"})
    sandal = SceneObject("sandal", attributes={"description": "a black leather sandal"})
    probe = [_manip("purple", "green", lookalike), _manip("red", "blue", sandal)]
    probe += [_manip("blue", "red"), _manip("red", "purple", lookalike)]
    out: dict[str, Any] = {}
    for tag, bundle, sc in (
        ("drive", drive, scores),
        ("manip", manip, {"embedding": manip.score_descriptions(probe)["embedding"]}),
    ):
        for name, s in sc.items():
            out[f"{tag}/{name}"] = {
                "threshold": bundle.thresholds[name],
                "scores": [float(v) for v in s],
                "flags": [bool(v) for v in bundle.flag(name, s)],
            }
    return out


@pytest.fixture(scope="module")
def now() -> dict[str, Any]:
    return behaviour()


def test_behaviour_matches_stored_values_of_the_old_code(now: dict[str, Any]) -> None:
    if os.environ.get("LOGSCAN_WRITE_BEHAVIOUR") == "1":
        DATA.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
    stored = json.loads(DATA.read_text())
    assert sorted(now) == sorted(stored)
    # float32 nets train and score with CPU-specific kernels (summation order, FMA): on an
    # AMD EPYC the autoencoder's scores differ from those stored on another CPU by 2.5e-7
    # relative. A change of behaviour moves them by orders of magnitude more.
    rtol = 1e-5
    for key, old in stored.items():
        new = now[key]
        assert new["threshold"] == pytest.approx(old["threshold"], rel=rtol, abs=1e-12), key
        np.testing.assert_allclose(new["scores"], old["scores"], rtol=rtol, atol=1e-12, err_msg=key)
        assert new["flags"] == old["flags"], key
    # The data is not degenerate: some probes are flagged, some are not, and at least one
    # threshold is <= 0 (the kNN text detector), where ties at the threshold must not flag.
    flags = [f for v in stored.values() for f in v["flags"]]
    assert any(flags) and not all(flags)
    assert any(v["threshold"] <= 0 for v in stored.values())
