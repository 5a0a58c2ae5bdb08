"""EfficientNet-Lite0 backbone: weights pinned and loaded strictly, features as documented."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from logscan.detectors.features import (
    FEATURE_DIM,
    LITE0_SHA256,
    EfficientNetLite0,
    FeatureExtractor,
    default_weights_path,
    load_lite0,
    sha256_file,
)
from logscan.errors import DetectorError


def test_default_weights_match_pinned_sha256() -> None:
    assert sha256_file(default_weights_path()) == LITE0_SHA256


def test_lite0_matches_reference_port() -> None:
    ref_mod = pytest.importorskip("efficientnet_lite_pytorch")
    ref = ref_mod.EfficientNet.from_pretrained(
        "efficientnet-lite0", weights_path=str(default_weights_path())
    )
    ref.eval()
    x = torch.randn(2, 3, 224, 224, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        _, logits = load_lite0()(x)
        expected = ref(x)
    torch.testing.assert_close(logits, expected, rtol=1e-5, atol=1e-5)


def test_load_lite0_rejects_wrong_weights(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pth"
    state = EfficientNetLite0().state_dict()
    state.pop("_fc.bias")
    torch.save(state, bad)
    with pytest.raises(DetectorError, match="not EfficientNet-Lite0 weights"):
        load_lite0(bad)


def test_load_lite0_accepts_user_weights_file(tmp_path: Path) -> None:
    own = tmp_path / "lite0.pth"
    shutil.copy(default_weights_path(), own)
    model = load_lite0(own)
    assert torch.equal(model._fc.weight, load_lite0()._fc.weight)


def test_extractor_features_shape_and_determinism(image_sets: dict[str, np.ndarray]) -> None:
    fe = FeatureExtractor(image_size=64, batch_size=7)
    images = image_sets["train"][:10]
    a, b = fe.extract(images), fe.extract(list(images))
    assert a.pooled.shape == (10, FEATURE_DIM) and a.pooled.dtype == np.float32
    assert a.logits is not None and a.logits.shape == (10, 1000)
    np.testing.assert_array_equal(a.pooled, b.pooled)
    # Batching does not change the result.
    one = FeatureExtractor(image_size=64, batch_size=32).extract(images)
    np.testing.assert_allclose(a.pooled, one.pooled, rtol=1e-4, atol=1e-5)


def test_extractor_rejects_non_uint8_frames() -> None:
    with pytest.raises(DetectorError, match="uint8 RGB"):
        FeatureExtractor().preprocess([np.zeros((8, 8, 3), dtype=np.float32)])


def test_extractor_custom_module_overrides_backbone() -> None:
    module = torch.nn.Sequential(torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten())
    fe = FeatureExtractor(image_size=32, module=module)
    img = np.full((1, 40, 50, 3), 127, dtype=np.uint8)
    feats = fe.extract(img)
    assert feats.pooled.shape == (1, 3) and feats.logits is None
    np.testing.assert_allclose(feats.pooled, 0.0, atol=1e-6)  # (127 - 127) / 128
