"""What every MiniLM text detector shares: descriptions in, the shared encoder and its runtime.

:class:`EmbeddingDetector`, :class:`CombinationDetector` (and ``state``) and
:class:`ResemblanceDetector` judge scene descriptions with the same offline MiniLM; they
take their input, their encoder and their list options through this one class.
"""

from __future__ import annotations

from typing import Any, ClassVar

from logscan.detectors.base import BaseDetector, InputKind
from logscan.detectors.onnx_runtime import resolve_runtime
from logscan.detectors.text import TextEncoder, shared_encoder
from logscan.errors import DetectorError
from logscan.records import SceneDescription


class TextDetector(BaseDetector):
    """A detector of scene descriptions on the shared MiniLM (``model_path``, ``runtime``)."""

    input_kind: ClassVar[InputKind] = "descriptions"
    #: A larger nominal bank only lowers distances: refit on everything after calibrating.
    refit_after_calibration: ClassVar[bool] = True

    model_path: str | None
    runtime: str

    def _init_text(self, model_path: str | None, runtime: str) -> None:
        """Keep the encoder's settings. The runtime is resolved here ("auto" is never kept;
        see ``TextEncoder``): ``auto`` runs a user's own model (``model_path``) on torch, its
        export being known to work only for the shipped BERT-style MiniLM."""
        self.model_path = model_path
        self.runtime = resolve_runtime("torch" if model_path and runtime == "auto" else runtime)

    def encoder(self) -> TextEncoder:
        return shared_encoder(self.model_path, self.runtime)

    def _check_input(self, X: Any) -> list[SceneDescription]:
        descs = list(X)
        for d in descs:
            if not isinstance(d, SceneDescription):
                raise DetectorError(
                    f"detector {self.name!r}: expected SceneDescription, got {type(d).__name__}"
                )
        return descs

    def _names(self, value: Any, key: str, what: str) -> list[str]:
        """``value`` as a list of non-empty, stripped strings, else DetectorError naming the
        detector and ``key``."""
        if isinstance(value, str) or not all(isinstance(c, str) and c.strip() for c in value):
            raise DetectorError(f"{self.name}: {key} must be a list of {what}, got {value!r}")
        return [c.strip() for c in value]


__all__ = ["TextDetector"]
