"""Anomaly detectors: classical image OOD baselines and a fast text-embedding detector.

Each follows scikit-learn's contract (:class:`Detector`): typed keyword config in
``__init__``, ``fit(X)`` -> self (setting ``offset_`` at the nominal quantile of
held-out scores), ``score_samples`` (higher = more anomalous), ``decision_function``
(> 0 = anomalous), ``explain`` (a :class:`~logscan.records.Reason` per flagged
sample), ``save``/``load``. A :class:`DetectorBundle` fits and persists several at
once and is all the scan calls.

Importing this package is light: the names below are loaded on first use, and
``DETECTORS`` imports a detector's module when that detector is looked up.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan._lazy import lazy_getattr
from logscan.detectors.registry import DETECTORS, get_detector

if TYPE_CHECKING:
    from logscan.detectors.autoencoder import AutoencoderDetector
    from logscan.detectors.base import BaseDetector, Detector, InputKind
    from logscan.detectors.bundle import DetectorBundle, fit_bundle, nominal_fingerprint
    from logscan.detectors.embedding import EmbeddingDetector, TextEncoder
    from logscan.detectors.features import BackboneFeatures, FeatureExtractor
    from logscan.detectors.mahalanobis import MahalanobisDetector
    from logscan.detectors.scod import Scod, ScodDetector

_LAZY = {
    "AutoencoderDetector": "logscan.detectors.autoencoder",
    "BaseDetector": "logscan.detectors.base",
    "Detector": "logscan.detectors.base",
    "InputKind": "logscan.detectors.base",
    "DetectorBundle": "logscan.detectors.bundle",
    "fit_bundle": "logscan.detectors.bundle",
    "nominal_fingerprint": "logscan.detectors.bundle",
    "EmbeddingDetector": "logscan.detectors.embedding",
    "TextEncoder": "logscan.detectors.embedding",
    "BackboneFeatures": "logscan.detectors.features",
    "FeatureExtractor": "logscan.detectors.features",
    "MahalanobisDetector": "logscan.detectors.mahalanobis",
    "Scod": "logscan.detectors.scod",
    "ScodDetector": "logscan.detectors.scod",
}

__getattr__ = lazy_getattr(__name__, globals(), _LAZY)

__all__ = [
    "DETECTORS",
    "AutoencoderDetector",
    "BackboneFeatures",
    "BaseDetector",
    "Detector",
    "DetectorBundle",
    "EmbeddingDetector",
    "FeatureExtractor",
    "InputKind",
    "MahalanobisDetector",
    "Scod",
    "ScodDetector",
    "TextEncoder",
    "fit_bundle",
    "get_detector",
    "nominal_fingerprint",
]
