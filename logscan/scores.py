"""How a score reads against its threshold: the one rule every layer uses."""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    import numpy as np

ScoreT = TypeVar("ScoreT", float, "np.ndarray")


def threshold_ratio(score: ScoreT, threshold: float) -> ScoreT:
    """How far ``score`` is past ``threshold``: ``score / threshold`` (1.0 at the threshold).

    The one rule for it: weighted fusion's soft votes, an interval's peak, the report
    and a detector's reason all read a score this way. Thresholds <= 0 (e.g. negative
    log-likelihoods) make a quotient meaningless (it would invert the order of
    scores); there the margin ``1 + score - threshold`` is used, which is also 1.0 at
    the threshold and grows with the score. Elementwise on an array of scores.
    """
    if threshold > 0:
        return score / threshold
    return 1.0 + score - threshold


__all__ = ["threshold_ratio"]
