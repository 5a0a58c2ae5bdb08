"""The scan's policies between its stages: which frames the LLM is asked about
(:class:`Cascade`) and how the detectors' scores and verdicts fuse into a frame's flag
(:func:`fuse_scored`, ``[fusion]``). Both read each detector's threshold as
:func:`~logscan.pipeline.stages.threshold_of` gives it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from logscan.pipeline.stages import threshold_of
from logscan.records import DetectorScore, Verdict

if TYPE_CHECKING:
    from logscan.config import FusionConfig
    from logscan.detectors.base import BaseDetector


@dataclass(frozen=True)
class Cascade:
    """Which frames the LLM is asked about: only those the fast detectors find worth it.

    A frame is worth asking when any detector did not score it, any score is past
    its threshold, or a text detector's score is past ``margin`` x its threshold.
    """

    margin: float = 0.8

    def worth_asking(
        self, scores: Mapping[str, float], detectors: Mapping[str, BaseDetector]
    ) -> bool:
        for name, score in scores.items():
            det = detectors[name]
            thr = threshold_of(det)
            if math.isnan(score):
                return True
            if score > thr:
                return True
            if det.kind == "text" and score > self.margin * thr:
                return True
        return False


def fuse_scored(
    fusion: FusionConfig,
    scores: Sequence[Mapping[str, float]],
    no_source: Sequence[bool],
    verdicts: Sequence[Verdict | None],
    detectors: Mapping[str, BaseDetector],
    *,
    fused: Sequence[str],
    known: Sequence[str],
) -> tuple[list[tuple[DetectorScore, ...]], list[bool | None]]:
    """Per frame, its detector scores and fused flag (``None``: no fused detector observed it),
    fused the way ``[fusion]`` says."""
    from logscan.fuse import fuse_frames  # numpy: not loaded by a rescan that reuses every log

    return fuse_frames(
        scores,
        no_source,
        verdicts,
        {d: threshold_of(det) for d, det in detectors.items()},
        fused=fused,
        image_detectors=[d for d, det in detectors.items() if det.kind == "image"],
        known=known,
        mode=fusion.mode,
        k=fusion.k,
        weights=dict(fusion.weights) or None,
        weighted_threshold=fusion.weighted_threshold,
    )


__all__ = ["Cascade", "fuse_scored"]
