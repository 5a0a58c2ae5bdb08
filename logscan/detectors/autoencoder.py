"""Convolutional autoencoder baseline: score = reconstruction error of a frame.

Trained on nominal frames (downscaled to ``size`` square) with an L2 loss,
Adam, a seeded shuffle and early stopping on a held-out tenth of the frames.
Pure torch on CPU; a few hundred 64 px frames train in seconds to minutes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import cv2
import numpy as np
import torch
from torch import nn

from logscan.detectors.base import BaseDetector, DetectorKind, as_images
from logscan.errors import DetectorError

if TYPE_CHECKING:
    from typing_extensions import Self


class ConvAutoencoder(nn.Module):
    """Three stride-2 conv layers down to a ``latent``-channel map, mirrored back up."""

    def __init__(self, width: int = 16, latent: int = 16) -> None:
        super().__init__()
        w = width
        self.encoder = nn.Sequential(
            nn.Conv2d(3, w, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(w, 2 * w, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(2 * w, 4 * w, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(4 * w, latent, 1),
        )
        self.decoder = nn.Sequential(
            nn.ConvTranspose2d(latent, 4 * w, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(4 * w, 2 * w, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(2 * w, w, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(w, 3, 3, padding=1),
            nn.Sigmoid(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(x))


class AutoencoderDetector(BaseDetector):
    """Reconstruction error (mean squared, pixels in [0, 1]) of a nominal-trained autoencoder."""

    name: ClassVar[str] = "autoencoder"
    kind: ClassVar[DetectorKind] = "image"

    def __init__(
        self,
        *,
        size: int = 64,
        width: int = 16,
        latent: int = 16,
        epochs: int = 60,
        batch_size: int = 32,
        lr: float = 2e-3,
        patience: int = 6,
        val_fraction: float = 0.1,
        seed: int = 0,
    ) -> None:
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

    def _tensor(self, batch: Any) -> torch.Tensor:
        images = as_images(batch, self.name)
        s = self.size
        out = np.empty((len(images), s, s, 3), dtype=np.float32)
        for i, img in enumerate(images):
            out[i] = cv2.resize(img, (s, s), interpolation=cv2.INTER_AREA)
        return torch.from_numpy(out / 255.0).permute(0, 3, 1, 2).contiguous()

    def fit(self, nominal: Any) -> Self:
        """Train on nominal frames ``(N, H, W, 3)`` uint8; deterministic for a seed."""
        x = self._tensor(nominal)
        n = x.shape[0]
        if n < 4:
            raise DetectorError(f"detector {self.name!r}: needs at least 4 nominal frames, got {n}")
        gen = torch.Generator().manual_seed(self.seed)
        torch.manual_seed(self.seed)
        perm = torch.randperm(n, generator=gen)
        n_val = max(1, round(self.val_fraction * n))
        val, train = x[perm[:n_val]], x[perm[n_val:]]
        model = ConvAutoencoder(self.width, self.latent)
        opt = torch.optim.Adam(model.parameters(), lr=self.lr)
        best, best_state, stale, history = float("inf"), model.state_dict(), 0, []
        for _epoch in range(self.epochs):
            model.train()
            order = torch.randperm(train.shape[0], generator=gen)
            for start in range(0, train.shape[0], self.batch_size):
                xb = train[order[start : start + self.batch_size]]
                opt.zero_grad()
                loss = ((model(xb) - xb) ** 2).mean()
                loss.backward()
                opt.step()
            model.eval()
            with torch.no_grad():
                val_loss = float(((model(val) - val) ** 2).mean())
            history.append(val_loss)
            if val_loss < best - 1e-6:
                best, stale = val_loss, 0
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            else:
                stale += 1
                if stale >= self.patience:
                    break
        model.load_state_dict(best_state)
        model.eval()
        self.model_ = model
        self.val_history_ = history
        self.fitted_ = True
        return self

    def score(self, batch: Any) -> np.ndarray:
        """Per-frame mean squared reconstruction error (float64)."""
        self._check_fitted()
        x = self._tensor(batch)
        out: list[np.ndarray] = []
        with torch.no_grad():
            for start in range(0, x.shape[0], self.batch_size):
                xb = x[start : start + self.batch_size]
                out.append(((self.model_(xb) - xb) ** 2).mean(dim=(1, 2, 3)).double().numpy())
        return np.concatenate(out) if out else np.zeros(0, dtype=np.float64)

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


__all__ = ["AutoencoderDetector", "ConvAutoencoder"]
