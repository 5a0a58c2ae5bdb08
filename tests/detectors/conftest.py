"""Synthetic nominal / out-of-distribution frames and descriptions for the detector tests.

Nominal frames are simple road scenes (sky gradient, gray road, lane marks, a
small car-like box at a random place); the out-of-distribution frames are
indoor-like scenes of large saturated tiles, which no nominal frame resembles.
"""

from __future__ import annotations

import numpy as np
import pytest

H, W = 96, 128


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Run the detector tests single-threaded: on a shared 2-core box, torch's
    intra-op threads spin against other processes (15x slower measured)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="module")
def _backbone_batches_of_32():
    """The backbone in batches of 32, the batching ``data/behaviour_v1.json`` was stored
    with. With one torch thread (above) batches of 8, the default now, move the features
    by up to 2e-5, and SCOD amplifies that: its threshold on these frames moves by 0.7 %
    and its share of tile frames flagged falls from >= 0.5 to 0.35 (measured)."""
    from logscan.detectors import features

    with pytest.MonkeyPatch.context() as m:
        m.setattr(features, "BATCH_SIZE", 32)
        yield


def road_scene(rng: np.random.Generator) -> np.ndarray:
    img = np.empty((H, W, 3), dtype=np.float64)
    horizon = int(rng.integers(36, 52))
    sky_top = np.array([90, 140, 220]) + rng.normal(0, 10, 3)
    sky_low = np.array([190, 210, 235]) + rng.normal(0, 10, 3)
    t = np.linspace(0, 1, horizon)[:, None, None]
    img[:horizon] = sky_top * (1 - t) + sky_low * t
    img[horizon:] = np.array([105, 105, 110]) + rng.normal(0, 6, 3)
    offset = int(rng.integers(-10, 10))
    for y in range(horizon + 4, H, 10):
        x = W // 2 + offset
        img[y : y + 5, x - 1 : x + 2] = 240
    cx, cy = int(rng.integers(10, W - 30)), int(rng.integers(horizon, H - 18))
    img[cy : cy + 12, cx : cx + 20] = rng.integers(30, 220, 3)
    img += rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def tile_scene(rng: np.random.Generator) -> np.ndarray:
    img = np.empty((H, W, 3), dtype=np.float64)
    n = int(rng.integers(3, 6))
    ys, xs = np.linspace(0, H, n + 1).astype(int), np.linspace(0, W, n + 1).astype(int)
    for i in range(n):
        for j in range(n):
            img[ys[i] : ys[i + 1], xs[j] : xs[j + 1]] = rng.integers(0, 256, 3)
    img += rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def frames(kind: str, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    make = road_scene if kind == "road" else tile_scene
    return np.stack([make(rng) for _ in range(n)])


@pytest.fixture(scope="session")
def image_sets() -> dict[str, np.ndarray]:
    """Training nominal, held-out nominal and out-of-distribution frames."""
    return {
        "train": frames("road", 60, 0),
        "held_out": frames("road", 40, 1),
        "ood": frames("tiles", 20, 2),
    }


#: Backbone input size for tests: small, so that CPU feature extraction stays fast.
TEST_IMAGE_SIZE = 64


@pytest.fixture(scope="session")
def feature_sets(image_sets: dict[str, np.ndarray]) -> dict[str, object]:
    """Lite0 features of :func:`image_sets`, computed once per session."""
    from logscan.detectors.features import shared_extractor

    fe = shared_extractor(None, TEST_IMAGE_SIZE)
    return {k: fe.extract(v) for k, v in image_sets.items()}


def gaussian_features(n: int, seed: int, shift: float = 0.0, dim: int = 48):
    """Cheap stand-in features: a fixed correlated Gaussian (plus a shift for OOD)."""
    from logscan.detectors.features import BackboneFeatures

    mix = np.random.default_rng(123).normal(size=(dim, dim)) / np.sqrt(dim)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, dim)) @ mix + shift
    return BackboneFeatures(x.astype(np.float32), None)
