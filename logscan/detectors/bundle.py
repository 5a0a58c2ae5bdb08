"""A fitted, calibrated set of detectors, saved as one versioned directory.

``fit_bundle`` fits every named detector on part of the nominal data and sets
its threshold from the scores *that same model* gives the held-out rest
(whole ``groups``, e.g. logs, or interleaved blocks), so the 95 % quantile
gives about 5 % false positives on unseen nominal data rather than on the
training frames. (Cross-fitting would calibrate one model's scores for
another: density scores such as a GMM's NLL are not comparable across fits.)
Detectors whose scores can only drop when more nominal data is added (kNN
banks) are refitted on everything afterwards, which keeps the threshold
conservative. Backbone features are computed once and shared.

Layout: ``manifest.json`` (format version, library versions, seed, nominal
fingerprint, per-detector config and threshold) plus one sub-directory per
detector written by :meth:`BaseDetector.save`.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import platform
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from logscan._io import atomic_write_text
from logscan.detectors.base import BaseDetector
from logscan.detectors.features import BackboneFeatures, FeatureDetector
from logscan.detectors.registry import get_detector
from logscan.errors import DetectorError
from logscan.records import SceneDescription

BUNDLE_FORMAT_VERSION = 1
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


def calibration_split(n: int, fraction: float, groups: Sequence[str] | None) -> np.ndarray:
    """Indices held out for calibration: whole groups (about ``fraction`` of the
    samples), else every few contiguous blocks so that all parts of the stream
    are represented."""
    if n < 4:
        raise DetectorError(f"fit_bundle: needs at least 4 nominal samples to calibrate, got {n}")
    if groups is not None:
        if len(groups) != n:
            raise DetectorError(f"fit_bundle: {len(groups)} groups for {n} nominal samples")
        uniq = list(dict.fromkeys(map(str, groups)))
        if len(uniq) >= 2:
            step = max(2, round(1 / fraction))
            held = {g for i, g in enumerate(uniq) if i % step == step - 1} or {uniq[-1]}
            return np.array([i for i, g in enumerate(groups) if str(g) in held], dtype=np.int64)
    step = max(2, round(1 / fraction))
    blocks = np.array_split(np.arange(n), min(n, 4 * step))
    return np.concatenate([blk for i, blk in enumerate(blocks) if i % step == step - 1])


def _make(name: str, seed: int, config: Mapping[str, Any]) -> BaseDetector:
    cls = get_detector(name)
    kwargs = dict(config)
    if "seed" in inspect.signature(cls.__init__).parameters and "seed" not in kwargs:
        kwargs["seed"] = seed
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise DetectorError(f"detector {name!r}: bad config {dict(config)!r}: {err}") from err


def _subset(data: Any, idx: np.ndarray) -> Any:
    if isinstance(data, BackboneFeatures):
        return BackboneFeatures(data.pooled[idx], None if data.logits is None else data.logits[idx])
    if isinstance(data, np.ndarray):
        return data[idx]
    return [data[i] for i in idx]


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

    @property
    def thresholds(self) -> dict[str, float]:
        return {n: float(d.threshold_) for n, d in self.detectors.items()}

    def score(self, name: str, batch: Any) -> np.ndarray:
        """Raw scores of one detector for ``batch`` (frames or descriptions, by its kind)."""
        return self[name].score(batch)

    def flag(self, name: str, scores: np.ndarray) -> np.ndarray:
        return self[name].flag(scores)

    def score_images(
        self, images: np.ndarray | Sequence[np.ndarray], names: Sequence[str] | None = None
    ) -> dict[str, np.ndarray]:
        """Image detectors' scores (all, or ``names``); backbone features computed once."""
        out: dict[str, np.ndarray] = {}
        feats: dict[tuple[Any, ...], BackboneFeatures] = {}
        for name in names if names is not None else list(self.detectors):
            det = self[name]
            if det.kind != "image":
                continue
            if isinstance(det, FeatureDetector):
                key = (det.weights_path, det.image_size, det.normalisation)
                if key not in feats:
                    feats[key] = det.extractor().extract(images)
                out[name] = det.score_features(feats[key])
            else:
                out[name] = det.score(images)
        return out

    def score_descriptions(self, descriptions: Sequence[SceneDescription]) -> dict[str, np.ndarray]:
        """Every text detector's scores."""
        return {n: d.score(descriptions) for n, d in self.detectors.items() if d.kind == "text"}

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
                "config": det.get_config(),
                "threshold": float(det.threshold_),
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
            n: {k: v for k, v in e.items() if k not in ("class", "kind", "config", "threshold")}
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
    calibration_fraction: float = 0.25,
    quantile: float = 0.95,
    fingerprint: str | None = None,
) -> DetectorBundle:
    """Fit and calibrate the named detectors on nominal frames and/or descriptions.

    ``groups`` (per description) and ``image_groups`` (per frame), e.g. the log
    each sample came from, keep a whole log on one side of the calibration
    split; ``calibration_fraction`` of the samples is held out. ``images`` is an ``(N, H, W, 3)`` uint8 array or a list of frames
    (sizes may differ). ``fingerprint`` overrides the one computed from the data
    (a caller that hashed the raw messages already). An image detector without
    ``images``, or a text detector without ``descriptions``, raises DetectorError.
    """
    config = config or {}
    dets = {name: _make(name, seed, config.get(name, {})) for name in names}
    feats: dict[tuple[Any, ...], BackboneFeatures] = {}
    info: dict[str, dict[str, Any]] = {}
    for name, det in dets.items():
        if det.kind == "image":
            if images is None or len(images) == 0:
                raise DetectorError(f"detector {name!r}: needs nominal images, none given")
            data: Any = images
            grp = image_groups
            if isinstance(det, FeatureDetector):
                key = (det.weights_path, det.image_size, det.normalisation)
                if key not in feats:
                    feats[key] = det.extractor().extract(images)
                data = feats[key]
        else:
            if not descriptions:
                raise DetectorError(f"detector {name!r}: needs nominal descriptions, none given")
            data, grp = list(descriptions), groups
        n = len(data)
        t0 = time.perf_counter()
        cal = calibration_split(n, calibration_fraction, grp)
        train = np.setdiff1d(np.arange(n), cal)
        _fit(det, _subset(data, train))
        det.calibrate(_score(det, _subset(data, cal)), quantile=quantile)
        if det.refit_after_calibration:
            _fit(det, data)
        info[name] = {
            "n_nominal": n,
            "fit_s": round(time.perf_counter() - t0, 3),
            "n_calibration": int(cal.size),
            "refit_on_all": det.refit_after_calibration,
            "quantile": quantile,
        }
    fp = fingerprint or nominal_fingerprint(images, descriptions, groups, image_groups)
    return DetectorBundle(dets, fingerprint=fp, seed=seed, info=info)


def _fit(det: BaseDetector, data: Any) -> None:
    if isinstance(det, FeatureDetector) and isinstance(data, BackboneFeatures):
        det.fit_features(data)
    else:
        det.fit(data)


def _score(det: BaseDetector, data: Any) -> np.ndarray:
    if isinstance(det, FeatureDetector) and isinstance(data, BackboneFeatures):
        return det.score_features(data)
    return np.asarray(det.score(data))


__all__ = [
    "BUNDLE_FORMAT_VERSION",
    "DetectorBundle",
    "fit_bundle",
    "library_versions",
    "nominal_fingerprint",
]
