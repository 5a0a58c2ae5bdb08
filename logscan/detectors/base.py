"""The detector contract and the plumbing every detector shares.

A detector follows scikit-learn's habits: ``__init__`` stores typed keyword
config only, ``fit`` returns ``self``, learned state ends in ``_``, and an
unfitted detector raises :class:`~logscan.errors.DetectorError`. ``score``
returns raw float64 scores (higher = more anomalous); the threshold is set
apart by ``calibrate`` (the paper's 95 % nominal quantile rule).

Persistence is a directory holding ``detector.json`` (name, config,
threshold, format version), ``state.npz`` (numpy arrays, loaded with
``allow_pickle=False``) and optionally ``model.pt`` (a torch ``state_dict``
loaded with ``weights_only=True``): no pickles of arbitrary objects.
"""

from __future__ import annotations

import inspect
import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol, TypeVar, runtime_checkable

import numpy as np

from logscan._io import atomic_path, atomic_write_bytes, atomic_write_text
from logscan.errors import DetectorError

#: Bump when the on-disk layout of a saved detector changes.
DETECTOR_FORMAT_VERSION = 1

DetectorKind = Literal["image", "text"]

D = TypeVar("D", bound="BaseDetector")


@runtime_checkable
class Detector(Protocol):
    """What the pipeline relies on; :class:`BaseDetector` implements the shared part."""

    name: ClassVar[str]
    kind: ClassVar[DetectorKind]
    threshold_: float

    def fit(self, nominal: Any) -> Detector: ...

    def score(self, batch: Any) -> np.ndarray: ...

    def calibrate(self, nominal_scores: np.ndarray, quantile: float = 0.95) -> Detector: ...

    def flag(self, scores: np.ndarray) -> np.ndarray: ...

    def save(self, path: Path | str) -> None: ...

    @classmethod
    def load(cls, path: Path | str) -> Detector: ...


class BaseDetector:
    """Config handling, calibration, flagging and (de)serialisation."""

    name: ClassVar[str] = "base"
    kind: ClassVar[DetectorKind] = "image"
    #: Whether fit_bundle may refit on all nominal data after calibrating on a
    #: held-out part (true only where more data can only lower nominal scores).
    refit_after_calibration: ClassVar[bool] = False

    # -- config -------------------------------------------------------------
    def get_config(self) -> dict[str, Any]:
        """The ``__init__`` keyword arguments as stored (JSON-ready)."""
        params = inspect.signature(type(self).__init__).parameters
        return {k: getattr(self, k) for k in params if k != "self"}

    def fit(self: D, nominal: Any) -> D:
        """Learn from nominal data; returns ``self``."""
        raise NotImplementedError

    def score(self, batch: Any) -> np.ndarray:
        """Raw float64 scores, one per sample, higher = more anomalous."""
        raise NotImplementedError

    # -- state --------------------------------------------------------------
    @property
    def is_fitted(self) -> bool:
        return bool(getattr(self, "fitted_", False))

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise DetectorError(f"detector {self.name!r}: not fitted (call fit() or load())")

    def _check_calibrated(self) -> float:
        threshold = getattr(self, "threshold_", None)
        if threshold is None:
            raise DetectorError(f"detector {self.name!r}: not calibrated (call calibrate())")
        return float(threshold)

    # -- threshold ----------------------------------------------------------
    def calibrate(self: D, nominal_scores: np.ndarray, quantile: float = 0.95) -> D:
        """Set ``threshold_`` to the ``quantile`` of held-out nominal scores."""
        scores = np.asarray(nominal_scores, dtype=np.float64).ravel()
        scores = scores[np.isfinite(scores)]
        if scores.size == 0:
            raise DetectorError(f"detector {self.name!r}: no finite nominal scores to calibrate on")
        if not 0.0 < quantile < 1.0:
            raise DetectorError(f"detector {self.name!r}: quantile {quantile!r} not in (0, 1)")
        self.threshold_ = float(np.quantile(scores, quantile))
        self.quantile_ = float(quantile)
        return self

    def flag(self, scores: np.ndarray) -> np.ndarray:
        """``scores > threshold_`` as a bool array."""
        return np.asarray(scores, dtype=np.float64) > self._check_calibrated()

    # -- persistence --------------------------------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        """Learned numpy state to save; subclasses override."""
        return {}

    def _set_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore what :meth:`_state_arrays` returned."""

    def _torch_state(self) -> dict[str, Any] | None:
        """A torch ``state_dict`` to save, if the detector has one."""
        return None

    def _set_torch_state(self, state: Mapping[str, Any]) -> None:
        """Restore what :meth:`_torch_state` returned."""

    def _extra_meta(self) -> dict[str, Any]:
        """Small JSON-ready learned state (label names, dims)."""
        return {}

    def _set_extra_meta(self, meta: Mapping[str, Any]) -> None:
        """Restore what :meth:`_extra_meta` returned."""

    def save(self, path: Path | str) -> None:
        """Write the detector to directory ``path`` (created; files replaced atomically)."""
        self._check_fitted()
        root = Path(path)
        root.mkdir(parents=True, exist_ok=True)
        meta = {
            "format_version": DETECTOR_FORMAT_VERSION,
            "name": self.name,
            "kind": self.kind,
            "config": self.get_config(),
            "threshold": getattr(self, "threshold_", None),
            "quantile": getattr(self, "quantile_", None),
            "extra": self._extra_meta(),
        }
        buf = io.BytesIO()
        np.savez(buf, **self._state_arrays())  # type: ignore[arg-type]
        atomic_write_bytes(root / "state.npz", buf.getvalue())
        torch_state = self._torch_state()
        if torch_state is not None:
            import torch

            with atomic_path(root / "model.pt") as tmp:
                torch.save(torch_state, tmp)
        atomic_write_text(root / "detector.json", json.dumps(meta, indent=2, sort_keys=True))

    @classmethod
    def load(cls: type[D], path: Path | str) -> D:
        """Read a detector written by :meth:`save`; raises DetectorError when unusable."""
        root = Path(path)
        try:
            meta = json.loads((root / "detector.json").read_text())
        except (OSError, ValueError) as err:
            raise DetectorError(f"{str(root)!r}: cannot read detector.json: {err}") from err
        if meta.get("format_version") != DETECTOR_FORMAT_VERSION:
            raise DetectorError(
                f"{str(root)!r}: detector format {meta.get('format_version')!r}, "
                f"expected {DETECTOR_FORMAT_VERSION}"
            )
        if meta.get("name") != cls.name:
            raise DetectorError(
                f"{str(root)!r}: holds detector {meta.get('name')!r}, not {cls.name!r}"
            )
        try:
            det = cls(**meta["config"])
        except TypeError as err:
            raise DetectorError(f"{str(root)!r}: bad detector config: {err}") from err
        try:
            with np.load(root / "state.npz", allow_pickle=False) as npz:
                det._set_state_arrays({k: npz[k] for k in npz.files})
            if (root / "model.pt").exists():
                import torch

                det._set_torch_state(
                    torch.load(root / "model.pt", map_location="cpu", weights_only=True)
                )
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise DetectorError(f"{str(root)!r}: cannot load detector state: {err}") from err
        det._set_extra_meta(meta.get("extra") or {})
        if meta.get("threshold") is not None:
            det.threshold_ = float(meta["threshold"])
            det.quantile_ = float(meta["quantile"]) if meta.get("quantile") is not None else 0.95
        det.fitted_ = True  # type: ignore[attr-defined]
        return det


def as_images(batch: Any, who: str) -> list[np.ndarray]:
    """Validate uint8 RGB frames: an ``(N, H, W, 3)`` array or a list of ``(H, W, 3)``."""
    if isinstance(batch, np.ndarray) and batch.ndim == 3:
        batch = batch[None]
    frames = list(batch)
    for i, img in enumerate(frames):
        if (
            not isinstance(img, np.ndarray)
            or img.ndim != 3
            or img.shape[-1] != 3
            or img.dtype != np.uint8
        ):
            shape = getattr(img, "shape", None)
            raise DetectorError(
                f"detector {who!r}: frame {i} is not uint8 RGB (H, W, 3): {getattr(img, 'dtype', type(img))} {shape}"
            )
    return frames


__all__ = ["DETECTOR_FORMAT_VERSION", "BaseDetector", "Detector", "DetectorKind", "as_images"]
