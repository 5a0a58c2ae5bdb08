"""Pure torch compute behind the detectors: networks and their training loops.

Nothing here knows about detectors, thresholds, persistence or logscan's records; the
estimators in ``logscan.detectors`` own that (anomalib's ``torch_model.py`` split).
"""

from __future__ import annotations

from logscan.detectors._nets.autoencoder import (
    ConvAutoencoder,
    error_maps,
    reconstruction_errors,
    train_autoencoder,
)
from logscan.detectors._nets.efficientnet import FEATURE_DIM, N_IMAGENET, EfficientNetLite0
from logscan.detectors._nets.scod import ClassifierHead, Scod, train_head

__all__ = [
    "FEATURE_DIM",
    "N_IMAGENET",
    "ClassifierHead",
    "ConvAutoencoder",
    "EfficientNetLite0",
    "Scod",
    "error_maps",
    "reconstruction_errors",
    "train_autoencoder",
    "train_head",
]
