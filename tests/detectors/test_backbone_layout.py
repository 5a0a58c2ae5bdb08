"""The backbone's fast path (inference_mode, channels-last) gives the features of the plain one."""

from __future__ import annotations

import copy

import numpy as np
import torch

from logscan.detectors.features import FeatureExtractor, load_lite0


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [rng.integers(0, 256, (90 + 7 * i, 120 + 11 * i, 3), dtype=np.uint8) for i in range(n)]


def test_extract_matches_nchw_no_grad_forward() -> None:
    fe = FeatureExtractor(image_size=96, batch_size=3)  # batches of 3, 3 and 1
    frames = _frames(7)
    got = fe.extract(frames)
    plain = copy.deepcopy(load_lite0()).to(memory_format=torch.contiguous_format)
    assert all(p.is_contiguous() for p in plain.parameters())  # the plain NCHW reference
    with torch.no_grad():
        x = fe.preprocess(frames).contiguous()
        assert x.is_contiguous()
        pooled, logits = plain(x)
    assert got.pooled.shape == (7, pooled.shape[1])
    np.testing.assert_allclose(got.pooled, pooled.numpy(), rtol=1e-4, atol=1e-4)
    assert got.logits is not None
    np.testing.assert_allclose(got.logits, logits.numpy(), rtol=1e-4, atol=1e-3)
    # different frames give different features: the comparison above is not vacuous
    assert np.abs(got.pooled[0] - got.pooled[1]).max() > 1e-2


def test_extract_is_deterministic_and_batch_independent() -> None:
    frames = _frames(5)
    a = FeatureExtractor(image_size=96, batch_size=2).extract(frames).pooled
    b = FeatureExtractor(image_size=96, batch_size=5).extract(frames).pooled
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
