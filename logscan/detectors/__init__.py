"""Anomaly detectors: classical image OOD baselines and a fast text-embedding detector.

Each follows one contract (:class:`Detector`): typed keyword config in
``__init__``, ``fit`` -> self, raw ``score`` (higher = more anomalous),
``calibrate`` at the 95 % nominal quantile, ``save``/``load``. A
:class:`DetectorBundle` fits, calibrates and persists several at once.
"""

from __future__ import annotations

from logscan.detectors.autoencoder import AutoencoderDetector
from logscan.detectors.base import BaseDetector, Detector
from logscan.detectors.bundle import DetectorBundle, fit_bundle, nominal_fingerprint
from logscan.detectors.embedding import EmbeddingDetector, TextEncoder
from logscan.detectors.features import BackboneFeatures, FeatureExtractor
from logscan.detectors.mahalanobis import MahalanobisDetector
from logscan.detectors.registry import DETECTORS, get_detector
from logscan.detectors.scod import Scod, ScodDetector

__all__ = [
    "DETECTORS",
    "AutoencoderDetector",
    "BackboneFeatures",
    "BaseDetector",
    "Detector",
    "DetectorBundle",
    "EmbeddingDetector",
    "FeatureExtractor",
    "MahalanobisDetector",
    "Scod",
    "ScodDetector",
    "TextEncoder",
    "fit_bundle",
    "get_detector",
    "nominal_fingerprint",
]
