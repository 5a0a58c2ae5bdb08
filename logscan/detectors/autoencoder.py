"""Convolutional autoencoder baseline: score = reconstruction error of a frame.

Trained on nominal frames (downscaled to ``size`` square) with an L2 loss,
Adam, a seeded shuffle and early stopping on a held-out tenth of the frames
(the net and its loop: ``_nets/autoencoder.py``). Pure torch on CPU; a few
hundred 64 px frames train in seconds.

The schedule (25 epochs at batch 16, learning rate 3e-3) replaced 60 epochs at batch 32
and 2e-3: 25/60 of the image passes, and on the sample episodes' 205 training frames
325 updates instead of 420. Measured by ``bench/detector_quality.py
--detectors autoencoder`` (AUROC old -> new): sample drives 0.65 -> 0.65, sample
episodes 0.40 -> 0.39, dev-corpus drives 0.73 -> 0.76, dev episodes 0.71 -> 0.67; the
sample manipulation fit took 15 -> 9 s in that run. The baseline is weak either way (on
the sample episodes it ranks neutral distractors above semantic ones). A flagged frame is explained
by its reconstruction-error heat map and the region where the error is largest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import cv2
import numpy as np
import torch

from logscan.detectors._nets.autoencoder import (
    ConvAutoencoder,
    error_maps,
    reconstruction_errors,
    train_autoencoder,
)
from logscan.detectors.base import (
    DEFAULT_CALIBRATION_FRACTION,
    DEFAULT_QUANTILE,
    BaseDetector,
    InputKind,
    ratio_text,
)
from logscan.detectors.inputs import as_images
from logscan.errors import DetectorError
from logscan.records import Reason

#: The heat map is split into GRID x GRID cells; a reason names the cell of largest error.
GRID = 4


#: The long side of a reason's stored heat map grid (cells).
HEATMAP_CELLS = 32


def coarse_heatmap(values: np.ndarray, cells: int = HEATMAP_CELLS) -> np.ndarray:
    """``values`` (float ``(H, W)``, larger is worse) averaged into a grid of at most ``cells``
    on the long side (aspect kept), the largest cell 255 (all zero without a positive value)."""
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    h, w = v.shape
    k = min(1.0, cells / max(h, w))
    gw, gh = max(1, round(w * k)), max(1, round(h * k))
    ys = np.linspace(0, h, gh + 1).astype(int)
    xs = np.linspace(0, w, gw + 1).astype(int)
    sums = np.add.reduceat(np.add.reduceat(v, ys[:-1], axis=0), xs[:-1], axis=1)
    grid = sums / (np.diff(ys)[:, None] * np.diff(xs)[None, :])
    top = float(grid.max(initial=0.0))
    if top <= 0.0:
        return np.zeros((gh, gw), np.uint8)
    return np.clip(np.rint(grid / top * 255.0), 0, 255).astype(np.uint8)


class AutoencoderDetector(BaseDetector):
    """Reconstruction error (mean squared, pixels in [0, 1]) of a nominal-trained autoencoder."""

    name: ClassVar[str] = "autoencoder"
    input_kind: ClassVar[InputKind] = "images"

    def __init__(
        self,
        *,
        size: int = 64,
        width: int = 16,
        latent: int = 16,
        epochs: int = 25,
        batch_size: int = 16,
        lr: float = 3e-3,
        patience: int = 6,
        val_fraction: float = 0.1,
        seed: int = 0,
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        self._init_calibration(quantile, calibration_fraction)
        if size % 8:
            raise DetectorError(f"autoencoder: size {size!r} must be a multiple of 8")
        self.size = size
        self.width = width
        self.latent = latent
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.patience = patience
        self.val_fraction = val_fraction
        self.seed = seed

    def _check_input(self, X: Any) -> list[np.ndarray]:
        return as_images(X, self.name)

    def _tensor(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        s = self.size
        out = np.empty((len(images), s, s, 3), dtype=np.float32)
        for i, img in enumerate(images):
            out[i] = cv2.resize(img, (s, s), interpolation=cv2.INTER_AREA)
        return torch.from_numpy(out / 255.0).permute(0, 3, 1, 2).contiguous()

    def _fit(self, images: list[np.ndarray]) -> None:
        """Train on nominal frames; deterministic for a seed."""
        x = self._tensor(images)
        n = x.shape[0]
        if n < 4:
            raise DetectorError(f"detector {self.name!r}: needs at least 4 nominal frames, got {n}")
        self.model_, self.val_history_ = train_autoencoder(
            x,
            width=self.width,
            latent=self.latent,
            epochs=self.epochs,
            batch_size=self.batch_size,
            lr=self.lr,
            patience=self.patience,
            val_fraction=self.val_fraction,
            seed=self.seed,
        )

    def _score(self, images: list[np.ndarray]) -> np.ndarray:
        """Per-frame mean squared reconstruction error (float64)."""
        return reconstruction_errors(self.model_, self._tensor(images), self.batch_size)

    def heatmaps(self, X: Any) -> list[np.ndarray]:
        """Per frame, the squared reconstruction error per pixel (mean over channels) at the
        frame's own size, float32 ``(H, W)``; its mean is about the frame's score."""
        self._check_fitted()
        images = self._check_input(X)
        maps = error_maps(self.model_, self._tensor(images), self.batch_size)
        return [
            cv2.resize(m, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
            for m, img in zip(maps, images, strict=True)
        ]

    def explain(self, X: Any, indices: Sequence[int] | None = None) -> list[list[Reason]]:
        """Score in multiples of the threshold, the cell of largest error, and the error's
        heat map (a coarse grid, :func:`coarse_heatmap`) for an overlay."""
        self._check_fitted()
        images = self._check_input(X)
        idx = range(len(images)) if indices is None else [int(i) for i in indices]
        chosen = [images[i] for i in idx]
        scores = self._score(chosen) if chosen else np.zeros(0)
        out: list[list[Reason]] = []
        for img, score, heat in zip(chosen, scores, self.heatmaps(chosen), strict=True):
            box = _hottest_cell(heat)
            x0, y0, x1, y1 = (round(v) for v in box)
            text = (
                f"reconstruction error {ratio_text(float(score), self.offset_)}; "
                f"largest in the region ({x0}, {y0})-({x1}, {y1}) of the {img.shape[1]}x{img.shape[0]} frame"
            )
            reason = Reason(
                self.name, text, float(score), self.offset_, box=box, heatmap=coarse_heatmap(heat)
            )
            out.append([reason])
        return out

    # -- persistence --------------------------------------------------------
    def _torch_state(self) -> dict[str, Any] | None:
        return self.model_.state_dict()

    def _set_torch_state(self, state: Mapping[str, Any]) -> None:
        model = ConvAutoencoder(self.width, self.latent)
        model.load_state_dict(dict(state), strict=True)
        model.eval()
        self.model_ = model

    def _extra_meta(self) -> dict[str, Any]:
        return {"val_history": self.val_history_}

    def _set_extra_meta(self, meta: Mapping[str, Any]) -> None:
        self.val_history_ = list(meta.get("val_history", []))


def _hottest_cell(heat: np.ndarray) -> tuple[float, float, float, float]:
    """The pixel box ``(x0, y0, x1, y1)`` of the GRID x GRID cell with the largest mean error."""
    h, w = heat.shape
    ys, xs = np.linspace(0, h, GRID + 1), np.linspace(0, w, GRID + 1)
    best, box = -1.0, (0.0, 0.0, float(w), float(h))
    for i in range(GRID):
        for j in range(GRID):
            cell = heat[int(ys[i]) : max(int(ys[i + 1]), int(ys[i]) + 1),
                        int(xs[j]) : max(int(xs[j + 1]), int(xs[j]) + 1)]  # fmt: skip
            value = float(cell.mean()) if cell.size else -1.0
            if value > best:
                best, box = value, (float(xs[j]), float(ys[i]), float(xs[j + 1]), float(ys[i + 1]))
    return box


__all__ = ["AutoencoderDetector", "ConvAutoencoder"]
