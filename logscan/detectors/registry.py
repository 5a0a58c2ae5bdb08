"""Detectors by name: the plain registry the bundle, the config and the CLI look names up in.

Each entry is a :class:`~logscan.detectors.base.BaseDetector` subclass that builds
itself from its config table (``from_config(section, seed=..., quantile=...)``) and
declares its capabilities as class variables: ``input_kind`` (``images``,
``features``, ``descriptions``), ``kind`` (``image``/``text``), ``needs_backbone``,
``profiles`` and ``refit_after_calibration``. Adding a detector is one class and
one line here; ``tests/detectors/test_registry.py`` runs the same contract over
every entry.
"""

from __future__ import annotations

from logscan.detectors.autoencoder import AutoencoderDetector
from logscan.detectors.base import BaseDetector
from logscan.detectors.embedding import EmbeddingDetector
from logscan.detectors.mahalanobis import MahalanobisDetector
from logscan.detectors.scod import ScodDetector
from logscan.errors import DetectorError

DETECTORS: dict[str, type[BaseDetector]] = {
    cls.name: cls
    for cls in (MahalanobisDetector, AutoencoderDetector, ScodDetector, EmbeddingDetector)
}


def get_detector(name: str) -> type[BaseDetector]:
    """The detector class registered as ``name``; DetectorError naming the choices if none."""
    try:
        return DETECTORS[name]
    except KeyError:
        raise DetectorError(
            f"unknown detector {name!r}; known: {', '.join(sorted(DETECTORS))}"
        ) from None


__all__ = ["DETECTORS", "get_detector"]
