"""Which nominal samples a detector calibrates on: held out whole groups (logs), or each
group in turn.

A threshold measured on the frames a detector was fitted on would be near zero for text
detectors, whose consecutive descriptions repeat; so calibration holds out whole logs
(:func:`calibration_split`), or, with ``calibration = "cross"``, every log once
(:func:`calibration_folds`). ``BaseDetector`` scores what these hold out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from logscan.errors import DetectorError


def calibration_split(n: int, fraction: float, groups: Sequence[str] | None) -> np.ndarray:
    """Indices held out for calibration: whole groups (about ``fraction`` of the
    samples), else every few contiguous blocks so that all parts of the stream
    are represented."""
    if n < 4:
        raise DetectorError(f"fit: needs at least 4 nominal samples to calibrate, got {n}")
    if groups is not None:
        if len(groups) != n:
            raise DetectorError(f"fit: {len(groups)} groups for {n} nominal samples")
        uniq = list(dict.fromkeys(map(str, groups)))
        if len(uniq) >= 2:
            step = max(2, round(1 / fraction))
            held = {g for i, g in enumerate(uniq) if i % step == step - 1} or {uniq[-1]}
            return np.array([i for i, g in enumerate(groups) if str(g) in held], dtype=np.int64)
    step = max(2, round(1 / fraction))
    blocks = np.array_split(np.arange(n), min(n, 4 * step))
    return np.concatenate([blk for i, blk in enumerate(blocks) if i % step == step - 1])


def calibration_folds(
    n: int, fraction: float, groups: Sequence[str] | None, cross: bool
) -> list[np.ndarray]:
    """The held-out index sets a detector calibrates on: with ``cross`` and two or more
    ``groups``, every group in turn (each log is once the unseen one); else the one
    :func:`calibration_split`."""
    if groups is not None and len(groups) != n:
        raise DetectorError(f"fit: {len(groups)} groups for {n} nominal samples")
    uniq = list(dict.fromkeys(map(str, groups))) if groups is not None else []
    if cross and groups is not None and len(uniq) >= 2:
        return [np.array([i for i, g in enumerate(groups) if str(g) == u]) for u in uniq]
    return [calibration_split(n, fraction, groups)]


__all__ = ["calibration_folds", "calibration_split"]
