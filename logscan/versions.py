"""Behaviour versions of the detectors, readable without importing a detector.

A detector's version is bumped when the scores of the same config change. It is
part of the fingerprint of a fitted bundle (``models.collect_nominal``: cached
bundles of an older version are refitted) and of a rescan's settings key
(``scan.incremental.settings_key``: per-log parts scored by an older version are
rescanned, not mixed with new scores). It lives here, not on the detector classes,
because the detectors package imports torch, and a rescan that reuses every log
must not. A detector not listed is at version 1; a plugin detector whose scores
change adds itself here.
"""

from __future__ import annotations

from collections.abc import Iterable

#: Detector name -> behaviour version (listed when above 1).
#: embedding 2: relevance weights (``off_lane_weight``, ``reactive``) and the basic colour
#: terms; 3: a reactive look-alike must be nearer a reactive class than an ordinary one.
#: mahalanobis, scod 2 and embedding 4: the backbone and MiniLM run on ONNX Runtime where it
#: is installed (outputs ~1e-5 from torch's; where it is not, a refit scores as before);
#: embedding 5: the lanes beside the ego lane weigh 1, like the ego lane.
#: embedding 6: a novelty threshold is at least ``threshold_floor`` (0.085, the wording noise).
#: embedding 7: the target score judges only objects whose colour is logged.
#: autoencoder 2: trained 25 epochs at batch 16 and learning rate 3e-3 (was 60 at 32 and 2e-3).
#: combination 2: a thing nearer a ``passive`` class (a traffic cone) takes part in no pair.
DETECTOR_BEHAVIOUR: dict[str, int] = {
    "autoencoder": 2,
    "combination": 2,
    "embedding": 7,
    "mahalanobis": 2,
    "scod": 2,
    "state": 2,  # a state counts once held for persist_s
}


def detector_versions(names: Iterable[str]) -> dict[str, int]:
    """The detectors among ``names`` above version 1, with their versions (sorted by name)."""
    return {
        n: DETECTOR_BEHAVIOUR[n] for n in sorted(set(names)) if DETECTOR_BEHAVIOUR.get(n, 1) > 1
    }


__all__ = ["DETECTOR_BEHAVIOUR", "detector_versions"]
