"""The convolutional autoencoder, its training loop and its per-pixel reconstruction error."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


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


def train_autoencoder(
    x: torch.Tensor,
    *,
    width: int,
    latent: int,
    epochs: int,
    batch_size: int,
    lr: float,
    patience: int,
    val_fraction: float,
    seed: int,
) -> tuple[ConvAutoencoder, list[float]]:
    """L2 training with Adam, a seeded shuffle and early stopping on a held-out share of ``x``
    (``(N, 3, S, S)`` floats in [0, 1]); returns the best model (eval mode) and the
    validation loss per epoch. Deterministic for a seed."""
    n = x.shape[0]
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    perm = torch.randperm(n, generator=gen)
    n_val = max(1, round(val_fraction * n))
    # Trained channels-last: oneDNN's transposed-convolution backward is faster in that
    # layout on CPU. The trained model goes back to the default layout, in which it is
    # scored and saved as before.
    cl = torch.channels_last
    x = x.contiguous(memory_format=cl)
    val, train = x[perm[:n_val]], x[perm[n_val:]]
    model = ConvAutoencoder(width, latent)
    model.to(memory_format=cl)  # type: ignore[call-overload]  # documented; not in the stubs
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    best, best_state, stale, history = float("inf"), model.state_dict(), 0, []
    for _epoch in range(epochs):
        model.train()
        order = torch.randperm(train.shape[0], generator=gen)
        for start in range(0, train.shape[0], batch_size):
            xb = train[order[start : start + batch_size]]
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
            if stale >= patience:
                break
    model.load_state_dict(best_state)
    model.to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
    model.eval()
    return model, history


def reconstruction_errors(model: nn.Module, x: torch.Tensor, batch_size: int) -> np.ndarray:
    """Mean squared reconstruction error per input, float64 ``(N,)``."""
    out: list[np.ndarray] = []
    with torch.no_grad():
        for start in range(0, x.shape[0], batch_size):
            xb = x[start : start + batch_size]
            out.append(((model(xb) - xb) ** 2).mean(dim=(1, 2, 3)).double().numpy())
    return np.concatenate(out) if out else np.zeros(0, dtype=np.float64)


def error_maps(model: nn.Module, x: torch.Tensor, batch_size: int) -> np.ndarray:
    """Squared reconstruction error per pixel, averaged over channels: float32 ``(N, S, S)``;
    the mean of a map is the input's :func:`reconstruction_errors` value."""
    out: list[np.ndarray] = []
    with torch.no_grad():
        for start in range(0, x.shape[0], batch_size):
            xb = x[start : start + batch_size]
            out.append(((model(xb) - xb) ** 2).mean(dim=1).float().numpy())
    if not out:
        return np.zeros((0, x.shape[-2], x.shape[-1]), dtype=np.float32)
    return np.concatenate(out)


__all__ = ["ConvAutoencoder", "error_maps", "reconstruction_errors", "train_autoencoder"]
