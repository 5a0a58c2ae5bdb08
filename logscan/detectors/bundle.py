"""A fitted, calibrated set of detectors, saved as one versioned directory.

``fit_bundle`` builds every named detector from its config table and fits it
(``fit`` holds out part of the nominal data, whole ``groups`` e.g. logs, and
sets ``offset_`` from the scores *that same model* gives the held-out rest, so
the quantile gives about 1 - q false positives on unseen nominal data rather
than on the training frames). Each detector gets the input its class declares
(``input_kind``): frames, backbone features (computed once per backbone
configuration and shared) or descriptions. The scan calls the bundle only: it
scores, decides, flags and explains by detector name, and never reads a
detector's attributes.

Layout: ``manifest.json`` (format version, library versions, seed, nominal
fingerprint, per-detector config and offset) plus one sub-directory per
detector written by :meth:`BaseDetector.save`.
"""

from __future__ import annotations

import hashlib
import json
import platform
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from logscan._io import atomic_write_text
from logscan.detectors.base import (
    DEFAULT_CALIBRATION_FRACTION,
    DEFAULT_QUANTILE,
    BaseDetector,
    DetectorKind,
    InputKind,
)
from logscan.detectors.calibration import calibration_split
from logscan.detectors.features import BackboneFeatures, FeatureDetector
from logscan.detectors.registry import get_detector
from logscan.errors import DetectorError
from logscan.records import Reason, SceneDescription
from logscan.sections import DetectConfig

BUNDLE_FORMAT_VERSION = 1
#: Per-detector manifest keys that describe the detector (the rest is fit info).
_MANIFEST_KEYS = ("class", "kind", "input_kind", "config", "offset", "threshold")
_LIBRARIES = ("logscan", "torch", "scikit-learn", "numpy", "transformers")


def library_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for lib in _LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "missing"
    return out


def nominal_fingerprint(
    images: np.ndarray | Sequence[np.ndarray] | None,
    descriptions: Sequence[SceneDescription] | None,
    groups: Sequence[str] | None = None,
    image_groups: Sequence[str] | None = None,
) -> str:
    """SHA-256 over the nominal frames (shape + bytes), description digests and groups."""
    h = hashlib.sha256(b"logscan-nominal-v1\n")
    if images is not None:
        h.update(f"images {len(images)}\n".encode())
        for img in images:
            arr = np.ascontiguousarray(img)
            h.update(f"{arr.shape} {arr.dtype}\n".encode())
            h.update(arr.tobytes())
    if descriptions is not None:
        h.update(f"descriptions {len(descriptions)}\n".encode())
        for d in descriptions:
            h.update(d.digest().encode())
    for g in (groups, image_groups):
        h.update(json.dumps(None if g is None else list(map(str, g))).encode())
    return h.hexdigest()


class DetectorBundle:
    """Fitted detectors by name, their thresholds, and where their nominal data came from."""

    def __init__(
        self,
        detectors: Mapping[str, BaseDetector],
        *,
        fingerprint: str,
        seed: int = 0,
        info: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        self.detectors: dict[str, BaseDetector] = dict(detectors)
        self.fingerprint = fingerprint
        self.seed = seed
        self.info: dict[str, dict[str, Any]] = {k: dict(v) for k, v in (info or {}).items()}

    def __getitem__(self, name: str) -> BaseDetector:
        try:
            return self.detectors[name]
        except KeyError:
            raise DetectorError(
                f"bundle has no detector {name!r}; it has {sorted(self.detectors)}"
            ) from None

    # -- what the scan asks -------------------------------------------------
    def names(self, kind: DetectorKind | None = None) -> list[str]:
        """The detectors' names (of one kind, ``"image"`` or ``"text"``, if given)."""
        return [n for n, d in self.detectors.items() if kind is None or d.kind == kind]

    def kind(self, name: str) -> DetectorKind:
        """``"image"`` (judged from frames) or ``"text"`` (from descriptions)."""
        return self[name].kind

    def input_kind(self, name: str) -> InputKind:
        return self[name].input_kind

    def offsets(self) -> dict[str, float]:
        """Each detector's ``offset_``: a score above it is anomalous."""
        return {n: float(d.offset_) for n, d in self.detectors.items()}

    @property
    def thresholds(self) -> dict[str, float]:
        """The same numbers as :meth:`offsets` (the name the scan and the tables use)."""
        return self.offsets()

    def score(self, name: str, batch: Any) -> np.ndarray:
        """Raw scores of one detector for ``batch``: frames for an image detector (features
        are computed here where it needs them), descriptions for a text detector."""
        if self[name].kind == "image":
            return self.score_images(batch, names=[name])[name]
        return self[name].score_samples(batch)

    def decision(self, name: str, scores: np.ndarray) -> np.ndarray:
        """``scores - offset``: > 0 is anomalous (for scores computed earlier, e.g. cached)."""
        return self[name].decide(scores)

    def flag(self, name: str, scores: np.ndarray) -> np.ndarray:
        """``decision(name, scores) > 0`` as a bool array (NaN scores never flag)."""
        return self.decision(name, scores) > 0

    def flags(self, scores: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """:meth:`flag` for every detector in ``scores``."""
        return {n: self.flag(n, s) for n, s in scores.items()}

    def score_images(
        self,
        images: np.ndarray | Sequence[np.ndarray],
        names: Sequence[str] | None = None,
        *,
        features: dict[tuple[Any, ...], BackboneFeatures] | None = None,
    ) -> dict[str, np.ndarray]:
        """Image detectors' scores (all, or ``names``); backbone features computed once per
        backbone configuration, into ``features`` when given (pass the same dict to
        :meth:`explain` so that reasons for these frames do not run the backbone again)."""
        out: dict[str, np.ndarray] = {}
        feats = {} if features is None else features
        for name in names if names is not None else list(self.detectors):
            det = self[name]
            if det.kind != "image":
                continue
            out[name] = det.score_samples(_input_for(det, images, feats))
        return out

    def score_descriptions(self, descriptions: Sequence[SceneDescription]) -> dict[str, np.ndarray]:
        """Every text detector's scores."""
        return {
            n: d.score_samples(descriptions) for n, d in self.detectors.items() if d.kind == "text"
        }

    def explain(
        self,
        name: str,
        batch: Any,
        indices: Sequence[int] | None = None,
        *,
        features: dict[tuple[Any, ...], BackboneFeatures] | None = None,
    ) -> list[list[Reason]]:
        """Reasons of one detector for the samples ``indices`` of ``batch`` (frames or
        descriptions, as for :meth:`score`), one list per sample. ``features``: the dict
        :meth:`score_images` filled for the same ``batch``, so its backbone pass is reused."""
        det = self[name]
        data = _input_for(det, batch, {} if features is None else features)
        return det.explain(data, indices)

    # -- persistence --------------------------------------------------------
    def save(self, path: Path | str) -> None:
        """Write ``manifest.json`` and one directory per detector under ``path``."""
        root = Path(path)
        root.mkdir(parents=True, exist_ok=True)
        entries = {}
        for name, det in self.detectors.items():
            det.save(root / name)
            entries[name] = {
                "class": type(det).__name__,
                "kind": det.kind,
                "input_kind": det.input_kind,
                "config": det.get_config(),
                "offset": float(det.offset_),
                **self.info.get(name, {}),
            }
        manifest = {
            "format_version": BUNDLE_FORMAT_VERSION,
            "created_unix": time.time(),
            "versions": library_versions(),
            "seed": self.seed,
            "fingerprint": self.fingerprint,
            "detectors": entries,
        }
        atomic_write_text(root / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True))

    @classmethod
    def load(cls, path: Path | str) -> DetectorBundle:
        """Read a bundle written by :meth:`save`; DetectorError if missing or incompatible."""
        root = Path(path)
        try:
            manifest = json.loads((root / "manifest.json").read_text())
        except (OSError, ValueError) as err:
            raise DetectorError(f"{str(root)!r}: not a detector bundle: {err}") from err
        if manifest.get("format_version") != BUNDLE_FORMAT_VERSION:
            raise DetectorError(
                f"{str(root)!r}: bundle format {manifest.get('format_version')!r}, expected {BUNDLE_FORMAT_VERSION}"
            )
        detectors = {name: get_detector(name).load(root / name) for name in manifest["detectors"]}
        info = {
            n: {k: v for k, v in e.items() if k not in _MANIFEST_KEYS}
            for n, e in manifest["detectors"].items()
        }
        return cls(
            detectors,
            fingerprint=manifest["fingerprint"],
            seed=int(manifest.get("seed", 0)),
            info=info,
        )

    @staticmethod
    def read_manifest(path: Path | str) -> dict[str, Any]:
        """The manifest alone (to compare fingerprints without loading models)."""
        try:
            return dict(json.loads((Path(path) / "manifest.json").read_text()))
        except (OSError, ValueError) as err:
            raise DetectorError(f"{str(path)!r}: not a detector bundle: {err}") from err


def fit_bundle(
    names: Sequence[str],
    *,
    images: np.ndarray | Sequence[np.ndarray] | None,
    descriptions: Sequence[SceneDescription] | None,
    seed: int = 0,
    config: Mapping[str, Mapping[str, Any]] | None = None,
    groups: Sequence[str] | None = None,
    image_groups: Sequence[str] | None = None,
    calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    quantile: float = DEFAULT_QUANTILE,
    fingerprint: str | None = None,
) -> DetectorBundle:
    """Fit the named detectors on nominal frames and/or descriptions.

    ``config`` holds one table per detector (``[detect.<name>]``); ``seed``,
    ``quantile`` and ``calibration_fraction`` apply where a table does not set
    them. ``groups`` (per description) and ``image_groups`` (per frame), e.g.
    the log each sample came from, keep a whole log on one side of the
    calibration split. ``images`` is an ``(N, H, W, 3)`` uint8 array or a list
    of frames (sizes may differ). ``fingerprint`` overrides the one computed
    from the data (a caller that hashed the raw messages already). An image
    detector without ``images``, or a text detector without ``descriptions``,
    raises DetectorError.
    """
    section = DetectConfig(
        quantile=quantile, calibration_fraction=calibration_fraction, detectors=config or {}
    )
    dets = {name: get_detector(name).from_config(section, seed=seed) for name in names}
    feats: dict[tuple[Any, ...], BackboneFeatures] = {}
    info: dict[str, dict[str, Any]] = {}
    for name, det in dets.items():
        if det.kind == "image":
            if images is None or len(images) == 0:
                raise DetectorError(f"detector {name!r}: needs nominal images, none given")
            data: Any = _input_for(det, images, feats)
            grp = image_groups
        else:
            if not descriptions:
                raise DetectorError(f"detector {name!r}: needs nominal descriptions, none given")
            data, grp = list(descriptions), groups
        t0 = time.perf_counter()
        det.fit(data, groups=grp)
        info[name] = {
            "n_nominal": len(data),
            "fit_s": round(time.perf_counter() - t0, 3),
            "n_calibration": det.n_calibration_,
            "refit_on_all": det.refit_after_calibration,
            "quantile": det.quantile,
        }
    fp = fingerprint or nominal_fingerprint(images, descriptions, groups, image_groups)
    return DetectorBundle(dets, fingerprint=fp, seed=seed, info=info)


def _input_for(
    det: BaseDetector, images: Any, feats: dict[tuple[Any, ...], BackboneFeatures]
) -> Any:
    """What an image detector takes for ``images``: the frames, or their backbone features
    (computed once per backbone configuration in ``feats``)."""
    if isinstance(det, FeatureDetector):
        if isinstance(images, BackboneFeatures):
            return images
        key = det.backbone_key()
        if key not in feats:
            feats[key] = det.features(images)
        return feats[key]
    return images


__all__ = [
    "BUNDLE_FORMAT_VERSION",
    "DetectorBundle",
    "calibration_split",
    "fit_bundle",
    "library_versions",
    "nominal_fingerprint",
]
