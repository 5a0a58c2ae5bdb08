"""The paper's classical baseline: PCA then a Gaussian mixture on pooled backbone features.

Score = negative log-likelihood of a frame's PCA-projected features under the
mixture fitted on nominal frames; with one component this is the Mahalanobis
distance (up to a constant). Fitting uses scikit-learn's PCA and
GaussianMixture; the saved state is plain arrays.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from sklearn.decomposition import PCA
from sklearn.mixture import GaussianMixture

from logscan.detectors.base import DEFAULT_CALIBRATION_FRACTION, DEFAULT_QUANTILE
from logscan.detectors.features import BackboneFeatures, FeatureDetector
from logscan.errors import DetectorError

_GMM_ARRAYS = ("weights_", "means_", "covariances_", "precisions_cholesky_")


class MahalanobisDetector(FeatureDetector):
    """PCA (``n_components``) + GaussianMixture (``n_mixtures``) on EfficientNet features."""

    name: ClassVar[str] = "mahalanobis"

    def __init__(
        self,
        *,
        n_components: int = 32,
        n_mixtures: int = 1,
        covariance_type: str = "full",
        reg_covar: float = 1e-3,
        seed: int = 0,
        weights_path: str | None = None,
        image_size: int = 224,
        normalisation: str = "tflite",
        runtime: str = "auto",
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        self._init_calibration(quantile, calibration_fraction)
        self.n_components = n_components
        self.n_mixtures = n_mixtures
        self.covariance_type = covariance_type
        self.reg_covar = reg_covar
        self.seed = seed
        self._init_backbone(weights_path, image_size, normalisation, runtime)

    def _fit(self, feats: BackboneFeatures) -> None:
        x = np.asarray(feats.pooled, dtype=np.float64)
        n = x.shape[0]
        if n < 3:
            raise DetectorError(f"detector {self.name!r}: needs at least 3 nominal frames, got {n}")
        # At most n/2 components: with fewer samples per dimension the fitted
        # covariance describes the training frames, not nominal data.
        n_comp = max(1, min(self.n_components, n // 2, x.shape[1]))
        pca = PCA(n_components=n_comp, random_state=self.seed).fit(x)
        z = pca.transform(x)
        # Scale so that reg_covar means the same thing whatever the feature scale.
        self.scale_ = np.sqrt(pca.explained_variance_).astype(np.float64)
        self.scale_[self.scale_ <= 0] = 1.0
        gmm = GaussianMixture(
            n_components=max(1, min(self.n_mixtures, n // 2)),
            covariance_type=self.covariance_type,
            reg_covar=self.reg_covar,
            random_state=self.seed,
            n_init=1,
        ).fit(z / self.scale_)
        self.pca_mean_ = pca.mean_.astype(np.float64)
        self.pca_components_ = pca.components_.astype(np.float64)
        self.gmm_ = gmm

    def _project(self, feats: BackboneFeatures) -> np.ndarray:
        x = np.asarray(feats.pooled, dtype=np.float64)
        return ((x - self.pca_mean_) @ self.pca_components_.T) / self.scale_

    def _score(self, feats: BackboneFeatures) -> np.ndarray:
        if len(feats) == 0:
            return np.zeros(0, dtype=np.float64)
        return -np.asarray(self.gmm_.score_samples(self._project(feats)), dtype=np.float64)

    # -- persistence --------------------------------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "pca_mean": self.pca_mean_,
            "pca_components": self.pca_components_,
            "scale": self.scale_,
        }
        for attr in _GMM_ARRAYS:
            arrays["gmm_" + attr.rstrip("_")] = np.asarray(getattr(self.gmm_, attr))
        return arrays

    def _set_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.pca_mean_ = arrays["pca_mean"]
        self.pca_components_ = arrays["pca_components"]
        self.scale_ = arrays["scale"]
        gmm = GaussianMixture(
            n_components=int(arrays["gmm_weights"].shape[0]), covariance_type=self.covariance_type
        )
        for attr in _GMM_ARRAYS:
            setattr(gmm, attr, arrays["gmm_" + attr.rstrip("_")])
        gmm.converged_ = True
        gmm.n_features_in_ = int(self.pca_components_.shape[0])
        self.gmm_ = gmm

    def _extra_meta(self) -> dict[str, Any]:
        return {"n_components_": int(self.pca_components_.shape[0])}


__all__ = ["MahalanobisDetector"]
