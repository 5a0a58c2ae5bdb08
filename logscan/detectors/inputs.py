"""What detectors take in: validated image batches, and rows of any validated input."""

from __future__ import annotations

from typing import Any

import numpy as np

from logscan.errors import DetectorError


def take(X: Any, idx: np.ndarray) -> Any:
    """Rows ``idx`` of validated input: an array, features (``.take``) or a list."""
    if isinstance(X, np.ndarray):
        return X[idx]
    if hasattr(X, "take"):
        return X.take(idx)
    return [X[int(i)] for i in idx]


def as_images(batch: Any, who: str) -> list[np.ndarray]:
    """Validate uint8 RGB frames: an ``(N, H, W, 3)`` array or a list of ``(H, W, 3)``."""
    if isinstance(batch, np.ndarray) and batch.ndim == 3:
        batch = batch[None]
    frames = list(batch)
    for i, img in enumerate(frames):
        if (
            not isinstance(img, np.ndarray)
            or img.ndim != 3
            or img.shape[-1] != 3
            or img.dtype != np.uint8
        ):
            shape = getattr(img, "shape", None)
            raise DetectorError(
                f"detector {who!r}: frame {i} is not uint8 RGB (H, W, 3): "
                f"{getattr(img, 'dtype', type(img))} {shape}"
            )
    return frames


__all__ = ["as_images", "take"]
