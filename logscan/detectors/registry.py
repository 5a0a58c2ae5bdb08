"""Detectors by name: the lazy registry the bundle, the config and the CLI look names up in.

Entries are lazy (``"module:Class"``): naming a detector in a config imports
nothing until its table is checked or a scan builds it. Each entry is a
:class:`~logscan.detectors.base.BaseDetector` subclass that builds itself from
the ``[detect]`` section (``from_config(section, seed=...)``, reading its
``[detect.<name>]`` table as its ``Options``) and declares its capabilities as
class variables: ``input_kind`` (``images``, ``features``, ``descriptions``),
``kind`` (``image``/``text``), ``needs_backbone``, ``profiles`` and
``refit_after_calibration``. Adding a detector is one class and one line here;
``tests/detectors/test_detector_registry.py`` runs the same contract over every entry.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan.errors import DetectorError
from logscan.registry import Registry, UnknownPlugin

if TYPE_CHECKING:
    from logscan.detectors.base import BaseDetector

DETECTORS: Registry[type[BaseDetector]] = Registry(
    "detector",
    {
        "mahalanobis": "logscan.detectors.mahalanobis:MahalanobisDetector",
        "autoencoder": "logscan.detectors.autoencoder:AutoencoderDetector",
        "scod": "logscan.detectors.scod:ScodDetector",
        "embedding": "logscan.detectors.embedding:EmbeddingDetector",
        "combination": "logscan.detectors.context:CombinationDetector",
        "state": "logscan.detectors.context:StateDetector",
        "resemblance": "logscan.detectors.resemblance:ResemblanceDetector",
    },
)


def get_detector(name: str) -> type[BaseDetector]:
    """The detector class registered as ``name``; DetectorError naming the choices if none."""
    try:
        return DETECTORS[name]
    except UnknownPlugin:
        raise DetectorError(
            f"unknown detector {name!r}; known: {', '.join(sorted(DETECTORS))}"
        ) from None


__all__ = ["DETECTORS", "get_detector"]
