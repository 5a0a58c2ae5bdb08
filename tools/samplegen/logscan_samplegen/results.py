"""What generating the samples produced: one :class:`LogResult` per log, in a :class:`SampleSet`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logscan_samplegen.scenarios import LogSpec


@dataclass(slots=True)
class LogResult:
    """What generating one log produced: its ground truth and a preview frame."""

    spec: LogSpec
    files: list[Path]
    groundtruth: dict[str, Any]
    preview: np.ndarray
    frames: int
    in_view_frames: int = 0


@dataclass(slots=True)
class SampleSet:
    """The result of :func:`generate_samples`."""

    root: Path
    logs: list[LogResult] = field(default_factory=list)

    @property
    def files(self) -> list[Path]:
        return [f for r in self.logs for f in r.files]


__all__ = ["LogResult", "SampleSet"]
