"""SCOD against the exact Laplace posterior-predictive quantity, and the detector on features."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from logscan.detectors.features import BackboneFeatures
from logscan.detectors.scod import Scod, ScodDetector


def _exact_scores(
    model: nn.Linear, x_fit: torch.Tensor, x_test: torch.Tensor, eps: float
) -> np.ndarray:
    """Dense Laplace: Σ = (Σ_i J̃ᵢᵀJ̃ᵢ + I/(2ε))⁻¹, score = √(tr(J̃ΣJ̃ᵀ)/(2ε)).

    For z = Wx + b, ∂z_c/∂W_{c'j} = δ_{cc'} x_j and ∂z_c/∂b_{c'} = δ_{cc'};
    the Fisher factor is L^{1/2} = diag(√p)(I − 1pᵀ). Parameters ordered (W row-major, b).
    """

    def jt(x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            p = torch.softmax(model(x[None])[0], dim=0).double()
        c = p.shape[0]
        jz = torch.cat([torch.kron(torch.eye(c), x.double()[None]), torch.eye(c)], dim=1)  # (C, P)
        sqrt_l = torch.diag(torch.sqrt(p)) @ (
            torch.eye(c, dtype=torch.float64) - p[None].expand(c, c)
        )
        return sqrt_l @ jz

    g = sum(jt(x).T @ jt(x) for x in x_fit)
    n_p = g.shape[0]
    sigma = torch.linalg.inv(g + torch.eye(n_p, dtype=torch.float64) / (2 * eps))
    return np.array(
        [float(torch.sqrt(torch.trace(jt(x) @ sigma @ jt(x).T) / (2 * eps))) for x in x_test]
    )


@pytest.mark.parametrize(("d", "c", "m", "k"), [(30, 3, 6, 12), (4, 3, 20, 15)])
def test_scod_sketch_matches_exact_laplace(d: int, c: int, m: int, k: int) -> None:
    torch.manual_seed(0)
    model = nn.Linear(d, c).double().float()
    x_fit = torch.randn(m, d)
    x_test = torch.cat([torch.randn(5, d), 3 * torch.randn(5, d)])
    eps = 0.7
    sketched = Scod(model, k=k, prior_eps=eps, seed=1).fit(x_fit, batch_size=4).score(x_test)
    exact = _exact_scores(model, x_fit, x_test, eps)
    # k covers rank(Ḡ) ≤ min(P, M·(C−1)): the sketch is exact up to float error.
    np.testing.assert_allclose(sketched, exact, rtol=1e-4, atol=1e-6)


def test_scod_truncated_sketch_is_upper_bound() -> None:
    torch.manual_seed(0)
    model = nn.Linear(30, 3)
    x_fit, x_test = torch.randn(40, 30), torch.randn(8, 30)
    exact = _exact_scores(model, x_fit, x_test, 1.0)
    low = Scod(model, k=5, prior_eps=1.0, seed=0).fit(x_fit).score(x_test)
    # Dropping eigen-directions can only leave more uncertainty unexplained.
    assert np.all(low >= exact - 1e-6)


def _blobs(seed: int, n: int, centre_seed: int = 99) -> BackboneFeatures:
    rng = np.random.default_rng(seed)
    centers = np.random.default_rng(centre_seed).normal(size=(3, 64))
    pooled = centers[rng.integers(0, 3, n)] + 0.3 * rng.normal(size=(n, 64))
    return BackboneFeatures(pooled.astype(np.float32), None)


def test_scod_detector_separates_unseen_clusters() -> None:
    # Unseen clusters, not a far shift: a confidently extrapolating head has a
    # small Fisher-scaled Jacobian far out (a known limit of SCOD).
    det = ScodDetector(n_classes=3, epochs=100).fit(_blobs(0, 120))
    nominal = det.score_samples(_blobs(1, 100))
    ood = det.score_samples(_blobs(2, 100, centre_seed=7))
    from sklearn.metrics import roc_auc_score

    auc = roc_auc_score(np.r_[np.zeros(100), np.ones(100)], np.r_[nominal, ood])
    assert auc > 0.9
