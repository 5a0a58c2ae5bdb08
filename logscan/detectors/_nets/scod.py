"""SCOD: Sketching Curvature for OOD Detection (Sharma, Azizan, Pavone, AAAI 2021).

:class:`Scod` wraps any torch classifier ``f_θ`` (here: a small head on
backbone features). With the categorical output scaled by the Fisher factor,
``z̃ = √p ⊙ (z − Σ p z)`` (``p`` held constant), the per-input Jacobian
``J̃ = ∂z̃/∂θ`` satisfies ``J̃ᵀJ̃ = Jᵀ(diag p − ppᵀ)J``, the Fisher of one input.
One pass over nominal inputs sketches ``Ḡ = (1/M) Σ_i J̃_iᵀJ̃_i`` with Gaussian
test matrices (Tropp et al. 2017: range sketch ``Y = ḠΩᵀ`` of width
``r = 2k+1`` and co-range sketch ``W = ΨḠ`` of height ``s = 4k+3``, total
``T = 6k+4``), then recovers its top-k eigenpairs ``(λ_j, u_j)``.

For a Gaussian prior of precision ``1/(2ε)`` around the trained weights, the
Laplace posterior is ``Σ = (MḠ + I/(2ε))⁻¹`` and the score is the predictive
spread normalised by the prior's:
``√(tr(J̃ Σ J̃ᵀ)/(2ε)) = √(‖J̃‖² − Σ_j λ_j/(λ_j + 1/(2Mε)) ‖J̃u_j‖²)``,
exact when k covers the spectrum of Ḡ (tested against the dense formula).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, jacrev, vmap

from logscan.errors import DetectorError


class Scod:
    """The SCOD computation for one classifier (pure torch, float64 sketch)."""

    def __init__(
        self, model: nn.Module, *, k: int = 20, prior_eps: float = 1.0, seed: int = 0
    ) -> None:
        self.model = model
        self.k = k
        self.prior_eps = prior_eps
        self.seed = seed
        self.names = [n for n, p in model.named_parameters() if p.requires_grad]
        self.n_params = sum(p.numel() for n, p in model.named_parameters() if n in self.names)
        self.eigs: torch.Tensor | None = None
        self.basis: torch.Tensor | None = None
        self.n_seen = 0

    # -- Jacobians ------------------------------------------------------------
    def fisher_jacobians(self, x: torch.Tensor) -> torch.Tensor:
        """Per-input Jacobians of the Fisher-scaled output: ``(N, C, P)`` float64."""
        params = {n: p.detach() for n, p in self.model.named_parameters() if n in self.names}
        buffers = dict(self.model.named_buffers())

        def scaled(theta: dict[str, torch.Tensor], xi: torch.Tensor) -> torch.Tensor:
            z = functional_call(self.model, (theta, buffers), (xi[None],))[0]
            p = torch.softmax(z, dim=-1).detach()
            return torch.sqrt(p) * (z - (p * z).sum())

        jac = vmap(jacrev(scaled), in_dims=(None, 0))(params, x)
        flat = [jac[n].reshape(x.shape[0], -1, params[n].numel()) for n in self.names]
        return torch.cat(flat, dim=2).to(torch.float64)

    # -- sketch ---------------------------------------------------------------
    def fit(self, inputs: torch.Tensor, batch_size: int = 64) -> Scod:
        """Sketch Ḡ over ``inputs`` in one pass and keep its top-k eigenpairs."""
        m = int(inputs.shape[0])
        if m == 0:
            raise DetectorError("scod: no nominal inputs to sketch")
        t = 6 * self.k + 4
        r = (t - 1) // 3
        s = t - r
        gen = torch.Generator().manual_seed(self.seed)
        omega = torch.randn(r, self.n_params, generator=gen, dtype=torch.float64)
        psi = torch.randn(s, self.n_params, generator=gen, dtype=torch.float64)
        y = torch.zeros(self.n_params, r, dtype=torch.float64)
        w = torch.zeros(s, self.n_params, dtype=torch.float64)
        for start in range(0, m, batch_size):
            a = self.fisher_jacobians(inputs[start : start + batch_size])
            a = a.reshape(-1, self.n_params)  # rows of all J̃_i stacked
            y += a.T @ (a @ omega.T)
            w += (psi @ a.T) @ a
        y /= m
        w /= m
        self.eigs, self.basis = _fixed_rank_eig(y, w, psi, self.k)
        self.n_seen = m
        return self

    def score(self, x: torch.Tensor, batch_size: int = 64) -> np.ndarray:
        """Posterior-predictive uncertainty per input (float64, ≥ 0)."""
        if self.eigs is None or self.basis is None:
            raise DetectorError("scod: not sketched (call fit())")
        delta = 1.0 / (2.0 * self.n_seen * self.prior_eps)
        weight = self.eigs / (self.eigs + delta)
        out: list[np.ndarray] = []
        for start in range(0, int(x.shape[0]), batch_size):
            jac = self.fisher_jacobians(x[start : start + batch_size])
            total = (jac**2).sum(dim=(1, 2))
            proj = ((jac @ self.basis) ** 2).sum(dim=1)  # (N, k)
            var = (total - proj @ weight).clamp_min(0.0)
            out.append(torch.sqrt(var).numpy())
        return np.concatenate(out) if out else np.zeros(0, dtype=np.float64)


def _fixed_rank_eig(
    y: torch.Tensor, w: torch.Tensor, psi: torch.Tensor, k: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-k eigenpairs of a PSD matrix from its sketches (Tropp et al., FixedRankSymApprox)."""
    q, _ = torch.linalg.qr(y, mode="reduced")  # (P, r')
    u, t = torch.linalg.qr(psi @ q, mode="reduced")  # (s, r'), (r', r')
    x = torch.linalg.solve_triangular(t, u.T @ w, upper=True)  # (r', P): A ≈ QX
    width = q.shape[1]
    u2, t2 = torch.linalg.qr(torch.cat([q, x.T], dim=1), mode="reduced")
    t_a, t_b = t2[:, :width], t2[:, width:]
    sym = (t_a @ t_b.T + t_b @ t_a.T) / 2.0
    d, v = torch.linalg.eigh(sym)
    d, v = d[-k:], v[:, -k:]
    return d.clamp_min(0.0), u2 @ v


class ClassifierHead(nn.Module):
    """The classifier SCOD wraps in logscan: standardised features -> hidden ReLU -> classes."""

    def __init__(self, d_in: int, hidden: int, n_classes: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.fc2 = nn.Linear(hidden, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(torch.relu(self.fc1(x)))


def train_head(
    x: torch.Tensor, targets: torch.Tensor, *, hidden: int, epochs: int, lr: float, seed: int
) -> tuple[ClassifierHead, float]:
    """Teach a :class:`ClassifierHead` soft targets ``(N, C)`` by full-batch Adam (weight decay
    1e-4); returns it in eval mode with the last training loss. Deterministic for a seed."""
    torch.manual_seed(seed)
    head = ClassifierHead(int(x.shape[1]), hidden, int(targets.shape[1]))
    opt = torch.optim.Adam(head.parameters(), lr=lr, weight_decay=1e-4)
    loss = torch.zeros(())
    for _ in range(epochs):
        opt.zero_grad()
        loss = -(targets * torch.log_softmax(head(x), dim=1)).sum(dim=1).mean()
        loss.backward()
        opt.step()
    head.eval()
    return head, float(loss.detach())


__all__ = ["ClassifierHead", "Scod", "train_head"]
