"""SCOD (Sharma, Azizan, Pavone, AAAI 2021) as a frame detector on backbone features.

The computation (Fisher-scaled Jacobians, the one-pass sketch of the Fisher and the
posterior-predictive score) is :class:`~logscan.detectors._nets.scod.Scod`; this module
chooses the classifier SCOD wraps (a small head trained on nominal features), owns its
targets, the feature projection and persistence.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch

from logscan.detectors._nets.scod import ClassifierHead, Scod, train_head
from logscan.detectors.base import DEFAULT_CALIBRATION_FRACTION, DEFAULT_QUANTILE
from logscan.detectors.features import BackboneFeatures, FeatureDetector
from logscan.errors import DetectorError


class ScodDetector(FeatureDetector):
    """SCOD over a small frame classifier head trained on nominal backbone features.

    The head is taught (soft cross-entropy) to reproduce the backbone's ImageNet
    posterior restricted to the ``n_classes`` classes most probable on the
    nominal frames; with a custom backbone without logits, k-means clusters of
    the nominal features are the classes. SCOD then wraps the whole head.
    """

    name: ClassVar[str] = "scod"

    def __init__(
        self,
        *,
        k: int = 50,
        prior_eps: float = 1.0,
        n_classes: int = 10,
        n_pca: int = 32,
        hidden: int = 16,
        epochs: int = 300,
        lr: float = 1e-2,
        seed: int = 0,
        weights_path: str | None = None,
        image_size: int = 224,
        normalisation: str = "tflite",
        runtime: str = "auto",
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        self._init_calibration(quantile, calibration_fraction)
        self.k = k
        self.prior_eps = prior_eps
        self.n_classes = n_classes
        self.n_pca = n_pca
        self.hidden = hidden
        self.epochs = epochs
        self.lr = lr
        self.seed = seed
        self._init_backbone(weights_path, image_size, normalisation, runtime)

    def _targets(self, feats: BackboneFeatures) -> tuple[np.ndarray, np.ndarray]:
        """Soft targets ``(N, C)`` and the class ids they stand for."""
        if feats.logits is not None:
            logits = torch.from_numpy(np.asarray(feats.logits, dtype=np.float32))
            prob = torch.softmax(logits, dim=1).numpy()
            classes = np.argsort(-prob.mean(axis=0), kind="stable")[: self.n_classes]
            sub = prob[:, classes] + 1e-6
            return sub / sub.sum(axis=1, keepdims=True), classes
        from sklearn.cluster import KMeans

        n_c = max(2, min(self.n_classes, len(feats) // 2))
        labels = KMeans(n_clusters=n_c, n_init=4, random_state=self.seed).fit_predict(feats.pooled)
        return np.eye(n_c, dtype=np.float64)[labels], -np.arange(1, n_c + 1)

    def _inputs(self, feats: BackboneFeatures) -> torch.Tensor:
        x = (np.asarray(feats.pooled, dtype=np.float64) - self.mean_) @ self.proj_
        return torch.from_numpy(x.astype(np.float32))

    def _fit(self, feats: BackboneFeatures) -> None:
        if len(feats) < 3:
            raise DetectorError(
                f"detector {self.name!r}: needs at least 3 nominal frames, got {len(feats)}"
            )
        pooled = np.asarray(feats.pooled, dtype=np.float64)
        self.mean_ = pooled.mean(axis=0)
        # PCA to n_pca coordinates (few parameters to sketch), one common scale so
        # that the leading coordinate has unit variance and weak ones stay weak.
        _, sing, vt = np.linalg.svd(pooled - self.mean_, full_matrices=False)
        n_keep = max(1, min(self.n_pca, int((sing > 1e-8 * sing[0]).sum())))
        scale = sing[0] / np.sqrt(max(1, pooled.shape[0] - 1))
        self.proj_ = vt[:n_keep].T / scale
        targets, self.classes_ = self._targets(feats)
        x = self._inputs(feats)
        tgt = torch.from_numpy(targets.astype(np.float32))
        head, self.train_loss_ = train_head(
            x, tgt, hidden=self.hidden, epochs=self.epochs, lr=self.lr, seed=self.seed
        )
        self.head_ = head
        self.scod_ = Scod(head, k=self.k, prior_eps=self.prior_eps, seed=self.seed).fit(x)

    def _score(self, feats: BackboneFeatures) -> np.ndarray:
        if len(feats) == 0:
            return np.zeros(0, dtype=np.float64)
        return self.scod_.score(self._inputs(feats))

    # -- persistence --------------------------------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        assert self.scod_.eigs is not None and self.scod_.basis is not None
        return {
            "mean": self.mean_,
            "proj": self.proj_,
            "classes": np.asarray(self.classes_, dtype=np.int64),
            "eigs": self.scod_.eigs.numpy(),
            "basis": self.scod_.basis.numpy(),
        }

    def _set_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.mean_, self.proj_ = arrays["mean"], arrays["proj"]
        self.classes_ = arrays["classes"]
        self._eigs = torch.from_numpy(arrays["eigs"])
        self._basis = torch.from_numpy(arrays["basis"])

    def _torch_state(self) -> dict[str, Any] | None:
        return self.head_.state_dict()

    def _set_torch_state(self, state: Mapping[str, Any]) -> None:
        head = ClassifierHead(int(self.proj_.shape[1]), self.hidden, int(self.classes_.shape[0]))
        head.load_state_dict(dict(state), strict=True)
        head.eval()
        self.head_ = head

    def _extra_meta(self) -> dict[str, Any]:
        return {"n_seen": self.scod_.n_seen, "train_loss": self.train_loss_}

    def _set_extra_meta(self, meta: Mapping[str, Any]) -> None:
        self.train_loss_ = float(meta.get("train_loss", float("nan")))
        self.scod_ = Scod(self.head_, k=self.k, prior_eps=self.prior_eps, seed=self.seed)
        self.scod_.eigs, self.scod_.basis = self._eigs, self._basis
        self.scod_.n_seen = int(meta["n_seen"])


__all__ = ["Scod", "ScodDetector"]
