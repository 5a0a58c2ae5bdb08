"""The detector contract and the plumbing every detector shares.

A detector follows scikit-learn's habits: ``__init__`` stores typed keyword
config only, ``fit(X)`` returns ``self``, learned state ends in ``_``, and an
unfitted detector raises :class:`~logscan.errors.DetectorError`.
``score_samples(X)`` returns raw float64 scores (higher = more anomalous);
``decision_function(X) = score_samples(X) - offset_`` is > 0 for an anomaly.
``fit`` sets ``offset_`` the paper's way: it holds out a ``calibration_fraction``
of ``X`` (whole ``groups`` where given), fits on the rest and takes the
``quantile`` of the held-out scores, so about ``1 - quantile`` of unseen nominal
data scores above it (refitting on all of ``X`` afterwards where more data can
only lower nominal scores). What ``X`` is, the class declares (``input_kind``).

Persistence is a directory holding ``detector.json`` (name, config, offset,
format version), ``state.npz`` (numpy arrays, loaded with ``allow_pickle=False``)
and optionally ``model.pt`` (a torch ``state_dict`` loaded with
``weights_only=True``): no pickles of arbitrary objects.
"""

from __future__ import annotations

import inspect
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol, TypeVar, runtime_checkable

import numpy as np

from logscan._io import atomic_path, atomic_write_bytes, atomic_write_text
from logscan.detectors.calibration import calibration_folds, calibration_split
from logscan.detectors.inputs import take
from logscan.detectors.options import check_fraction, check_quantile, options_type
from logscan.errors import DetectorError
from logscan.records import Reason
from logscan.scores import threshold_ratio
from logscan.sections import DetectConfig

#: Bump when the on-disk layout of a saved detector changes (format 1 files written
#: before the offset rename, with a "threshold" key, still load).
DETECTOR_FORMAT_VERSION = 1

#: What ``fit``/``score_samples`` take: uint8 RGB frames, backbone features
#: (:class:`~logscan.detectors.features.BackboneFeatures`) or scene descriptions.
InputKind = Literal["images", "features", "descriptions"]
#: The coarse kind the scan groups detectors by: judged from pixels or from text.
DetectorKind = Literal["image", "text"]

DEFAULT_QUANTILE = 0.95
#: Bins of the held-out nominal score histogram a fitted detector keeps (report, run.json).
CALIBRATION_BINS = 24
DEFAULT_CALIBRATION_FRACTION = 0.25

D = TypeVar("D", bound="BaseDetector")


@runtime_checkable
class Detector(Protocol):
    """What the bundle relies on; :class:`BaseDetector` implements the shared part."""

    name: ClassVar[str]
    input_kind: ClassVar[InputKind]
    kind: ClassVar[DetectorKind]
    needs_backbone: ClassVar[bool]
    profiles: ClassVar[tuple[str, ...]]
    refit_after_calibration: ClassVar[bool]
    #: The ``[detect.<name>]`` table's type (one frozen dataclass per detector).
    Options: ClassVar[type]
    offset_: float

    @classmethod
    def from_config(cls, section: DetectConfig, **defaults: Any) -> Detector: ...

    def fit(self, X: Any, *, groups: Sequence[str] | None = None) -> Detector: ...

    def score_samples(self, X: Any) -> np.ndarray: ...

    def decision_function(self, X: Any) -> np.ndarray: ...

    def explain(self, X: Any, indices: Sequence[int] | None = None) -> list[list[Reason]]: ...

    def save(self, path: Path | str) -> None: ...

    @classmethod
    def load(cls, path: Path | str) -> Detector: ...


class BaseDetector:
    """Config, held-out calibration, decision, reasons and (de)serialisation.

    Subclasses set the class variables, store their keyword config in ``__init__``
    (calling :meth:`_init_calibration`) and implement ``_check_input``, ``_fit``,
    ``_score`` and the persistence hooks.
    """

    name: ClassVar[str] = "base"
    input_kind: ClassVar[InputKind] = "images"
    #: Whether the detector works on the shared image backbone's features.
    needs_backbone: ClassVar[bool] = False
    #: The scan profiles the detector can judge.
    profiles: ClassVar[tuple[str, ...]] = ("driving", "manipulation")
    #: Whether fit refits on all nominal data after calibrating on a held-out part
    #: (true only where more data can only lower nominal scores).
    refit_after_calibration: ClassVar[bool] = False
    #: (A detector's behaviour version, bumped when the scores of the same config change,
    #: is in :data:`logscan.versions.DETECTOR_BEHAVIOUR`, readable without importing it.)
    #: Config keys added after bundles were saved, with the value that gives the behaviour
    #: of before: :meth:`load` uses it where a saved config lacks the key.
    saved_before: ClassVar[Mapping[str, Any]] = {}

    #: Derived from ``input_kind``: ``"text"`` for descriptions, else ``"image"``.
    kind: ClassVar[DetectorKind] = "image"

    quantile: float
    #: The nominal score histogram read back by :meth:`load` (``calibration_summary``).
    calibration_summary_: dict[str, Any] | None = None
    calibration_fraction: float

    #: The ``[detect.<name>]`` table's type: a frozen dataclass of the keyword options
    #: ``__init__`` takes, with its defaults (made per subclass from the signature, so the
    #: options are declared once).
    Options: ClassVar[type]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.kind = "text" if cls.input_kind == "descriptions" else "image"
        cls.Options = options_type(cls)

    def _init_calibration(self, quantile: float, calibration_fraction: float) -> None:
        self.quantile = check_quantile(quantile, f"detector {self.name!r}: quantile")
        self.calibration_fraction = check_fraction(
            calibration_fraction, f"detector {self.name!r}: calibration_fraction"
        )

    # -- config -------------------------------------------------------------
    @classmethod
    def config_keys(cls) -> tuple[str, ...]:
        """The keyword options ``__init__`` takes."""
        return tuple(k for k in inspect.signature(cls.__init__).parameters if k != "self")

    def get_config(self) -> dict[str, Any]:
        """The ``__init__`` keyword arguments as stored (JSON-ready)."""
        return {k: getattr(self, k) for k in self.config_keys()}

    @classmethod
    def options(cls, table: Mapping[str, Any], **defaults: Any) -> Any:
        """A ``[detect.<name>]`` table as this detector's :attr:`Options`; ``defaults`` (seed,
        quantile, ...) fill the keys the table does not set and the detector takes. An
        unknown key raises DetectorError naming the detector and the known keys."""
        keys = cls.config_keys()
        unknown = sorted(set(table) - set(keys))
        if unknown:
            raise DetectorError(
                f"detector {cls.name!r}: unknown option(s) {', '.join(map(repr, unknown))} "
                f"(known: {', '.join(keys)})"
            )
        kwargs = {k: v for k, v in defaults.items() if k in keys and v is not None}
        kwargs.update(table)
        return cls.Options(**kwargs)

    @classmethod
    def from_config(cls: type[D], section: DetectConfig, **defaults: Any) -> D:
        """Build from the ``[detect]`` section (this detector's table, see
        :meth:`DetectConfig.plugin_options`); bad values raise DetectorError."""
        opts = section.plugin_options(cls.name, **defaults)
        kwargs = {f.name: getattr(opts, f.name) for f in fields(opts)}
        try:
            return cls(**kwargs)
        except TypeError as err:
            table = dict(section.detectors.get(cls.name, {}))
            raise DetectorError(f"detector {cls.name!r}: bad config {table!r}: {err}") from err

    # -- the estimator ------------------------------------------------------
    def _check_input(self, X: Any) -> Any:
        """``X`` validated and normalised for this detector's ``input_kind``."""
        raise NotImplementedError

    def _fit(self, X: Any) -> None:
        """Learn from validated nominal data (no calibration)."""
        raise NotImplementedError

    def _score(self, X: Any) -> np.ndarray:
        """Raw float64 scores of validated data, higher = more anomalous."""
        raise NotImplementedError

    def fit(self: D, X: Any, *, groups: Sequence[str] | None = None) -> D:
        """Fit on nominal ``X`` and set ``offset_`` from held-out scores; returns ``self``.

        ``groups`` (one label per sample, e.g. its log) keeps a group on one side of the
        calibration split.
        """
        X = self._check_input(X)
        cal = calibration_split(_count(X), self.calibration_fraction, groups)
        scores = self._held_out_scores(X, [cal])
        self.offset_ = float(np.quantile(scores, self.quantile))
        self.n_calibration_ = int(cal.size)
        if self.refit_after_calibration:
            self._fit(X)
        return self

    def _fit_held_out(self, X: Any, groups: Sequence[str] | None, cross: bool) -> None:
        """Calibrate on held-out nominal data, then refit on all of ``X`` (validated): with
        ``cross``, every group (log) is scored once against a model fitted on the others and
        the scores are pooled; else the one :func:`calibration_split`. Sets
        ``calibrated_threshold_`` (the ``quantile`` of those scores), ``n_calibration_`` and
        ``calibration_scores_``; the caller sets ``offset_`` from it (a floor, a mode)."""
        folds = calibration_folds(_count(X), self.calibration_fraction, groups, cross)
        scores = self._held_out_scores(X, folds)
        self.calibrated_threshold_ = float(np.quantile(scores, self.quantile))
        self.n_calibration_ = int(scores.size)
        self._fit(X)

    def _held_out_scores(self, X: Any, folds: Sequence[np.ndarray]) -> np.ndarray:
        """Each fold's finite scores under a model fitted on the rest, pooled, and kept sorted
        as ``calibration_scores_`` (the report's distribution); the model is left fitted on
        the last fold's rest."""
        n = _count(X)
        pooled = []
        for held in folds:
            self._fit(take(X, np.setdiff1d(np.arange(n), held)))
            self.fitted_ = True
            pooled.append(np.asarray(self._score(take(X, held)), dtype=np.float64).ravel())
        scores = np.concatenate(pooled)
        scores = scores[np.isfinite(scores)]
        if scores.size == 0:
            raise DetectorError(f"detector {self.name!r}: no finite nominal scores to calibrate on")
        self.calibration_scores_ = np.sort(scores)
        return scores

    def score_samples(self, X: Any) -> np.ndarray:
        """Raw float64 scores, one per sample, higher = more anomalous."""
        self._check_fitted()
        return np.asarray(self._score(self._check_input(X)), dtype=np.float64)

    def decision_function(self, X: Any) -> np.ndarray:
        """``score_samples(X) - offset_``: > 0 means anomalous."""
        return self.decide(self.score_samples(X))

    def decide(self, scores: np.ndarray) -> np.ndarray:
        """``scores - offset_`` for scores computed earlier (e.g. read from a cache)."""
        self._check_fitted()
        return np.asarray(scores, dtype=np.float64) - self.offset_

    def explain(self, X: Any, indices: Sequence[int] | None = None) -> list[list[Reason]]:
        """Reasons for the samples at ``indices`` (all by default), one list per sample."""
        self._check_fitted()
        scores = self.score_samples(X)
        idx = range(len(scores)) if indices is None else [int(i) for i in indices]
        return [[self.score_reason(float(scores[i]))] for i in idx]

    def score_reason(self, score: float, **extra: Any) -> Reason:
        """A reason giving ``score`` against the threshold (in multiples of it when > 0)."""
        return Reason(
            self.name,
            f"{self.name}: {ratio_text(score, self.offset_)}",
            score,
            self.offset_,
            **extra,
        )

    def calibration_summary(self) -> dict[str, Any] | None:
        """The held-out nominal scores the threshold was taken from, as a histogram:
        ``n``, ``min``, ``max``, ``quantile`` and ``counts`` (:data:`CALIBRATION_BINS` equal
        bins from ``min`` to ``max``); ``None`` for a detector saved before it was kept."""
        scores = getattr(self, "calibration_scores_", None)
        if scores is None or not len(scores):
            return self.calibration_summary_
        s = np.asarray(scores, dtype=np.float64)
        lo, hi = float(s.min()), float(s.max())
        counts, _ = np.histogram(s, bins=CALIBRATION_BINS, range=(lo, hi if hi > lo else lo + 1.0))
        return {"n": int(s.size), "min": lo, "max": hi, "quantile": float(self.quantile),
                "counts": [int(c) for c in counts]}  # fmt: skip

    # -- state --------------------------------------------------------------
    @property
    def is_fitted(self) -> bool:
        return bool(getattr(self, "fitted_", False)) and hasattr(self, "offset_")

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise DetectorError(f"detector {self.name!r}: not fitted (call fit() or load())")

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
        extra = dict(self._extra_meta())
        meta = {
            "format_version": DETECTOR_FORMAT_VERSION,
            "name": self.name,
            "input_kind": self.input_kind,
            "config": self.get_config(),
            "offset": self.offset_,
            "n_calibration": getattr(self, "n_calibration_", None),
            "calibration": self.calibration_summary(),
            "extra": extra,
        }
        arrays = dict(self._state_arrays())
        # what every held-out calibration leaves (the report's distribution, the quantile
        # before a floor): kept for every detector that has it
        if getattr(self, "calibration_scores_", None) is not None:
            arrays.setdefault("calibration_scores", self.calibration_scores_)
        if getattr(self, "calibrated_threshold_", None) is not None:
            extra.setdefault("calibrated_threshold", self.calibrated_threshold_)
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # type: ignore[arg-type]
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
        config = dict(meta["config"])
        for key, old in cls.saved_before.items():  # a key added later: the behaviour of before
            config.setdefault(key, old)
        if "quantile" not in config and meta.get("quantile") is not None:
            config["quantile"] = meta["quantile"]  # written before the quantile was config
        try:
            det = cls(**config)
        except (TypeError, DetectorError) as err:
            raise DetectorError(f"{str(root)!r}: bad detector config: {err}") from err
        offset = meta.get("offset", meta.get("threshold"))
        if offset is None:
            raise DetectorError(f"{str(root)!r}: detector was saved without an offset")
        try:
            with np.load(root / "state.npz", allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
            det._set_state_arrays(arrays)
            if "calibration_scores" in arrays and arrays["calibration_scores"].size:
                det.calibration_scores_ = arrays["calibration_scores"]
            if (root / "model.pt").exists():
                import torch

                det._set_torch_state(
                    torch.load(root / "model.pt", map_location="cpu", weights_only=True)
                )
            extra = meta.get("extra") or {}
            det._set_extra_meta(extra)
            if extra.get("calibrated_threshold") is not None:
                det.calibrated_threshold_ = float(extra["calibrated_threshold"])
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise DetectorError(f"{str(root)!r}: cannot load detector state: {err}") from err
        det.offset_ = float(offset)
        if meta.get("n_calibration") is not None:
            det.n_calibration_ = int(meta["n_calibration"])
        if isinstance(meta.get("calibration"), Mapping):
            det.calibration_summary_ = dict(meta["calibration"])
        det.fitted_ = True
        return det


def ratio_text(score: float, offset: float) -> str:
    """``score`` against the threshold: in multiples of it when it is > 0, else as a margin."""
    if not np.isfinite(score):
        return f"score {score} (not finite), threshold {offset:.4g}"
    if offset > 0:
        return (
            f"score {score:.4g} = {threshold_ratio(score, offset):.2f}x the threshold {offset:.4g}"
        )
    return f"score {score:.4g}, {score - offset:+.4g} from the threshold {offset:.4g}"


def _count(X: Any) -> int:
    return len(X)


__all__ = [
    "CALIBRATION_BINS",
    "DEFAULT_CALIBRATION_FRACTION",
    "DEFAULT_QUANTILE",
    "DETECTOR_FORMAT_VERSION",
    "BaseDetector",
    "Detector",
    "DetectorKind",
    "InputKind",
    "ratio_text",
]
