"""Simulated perception output: an exact stack and a noisy one with documented error rates.

The exact topic lists every perceivable object with the drawn box (the paper's
"ground-truth descriptions"). The noisy topic perturbs it the way the paper
saw OWL-ViT err on simulator frames: objects dropped, predicates swapped
(a real stop sign reported "on a billboard"), labels confused, boxes jittered
and objects hallucinated. Every draw comes from one seeded generator per log.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from logscan_samplegen.drive_world import H, Seen, W

#: Per-object probability that the noisy stack misses an object.
DROP_P = 0.05
#: Per-object probability that the predicate is replaced by a wrong one.
PREDICATE_SWAP_P = 0.03
#: Per-object probability that the label is confused with a similar class.
LABEL_SWAP_P = 0.02
#: Per-frame probability of one hallucinated object.
HALLUCINATE_P = 0.05
#: Box corners move by N(0, BOX_JITTER * box size) pixels.
BOX_JITTER = 0.04
#: Scores move by N(0, SCORE_JITTER), clipped to [0.3, 0.99].
SCORE_JITTER = 0.05

NOISE_RATES: dict[str, float] = {
    "drop_p": DROP_P,
    "predicate_swap_p": PREDICATE_SWAP_P,
    "label_swap_p": LABEL_SWAP_P,
    "hallucinate_p": HALLUCINATE_P,
    "box_jitter": BOX_JITTER,
    "score_jitter": SCORE_JITTER,
}

#: Wrong predicate given to an object by the noisy stack, by (label, true predicate).
WRONG_PREDICATE: dict[tuple[str, str], str] = {
    ("stop sign", "at the intersection"): "on a billboard",
    ("stop sign", "on a billboard"): "by the road",
    ("stop sign", "on a poster"): "by the road",
    ("traffic light", "above the road"): "on a billboard",
    ("traffic light", "on a truck"): "above the road",
    ("car", "on the road"): "on the sidewalk",
    ("car", "parked by the road"): "on the road",
    ("pedestrian", "on the sidewalk"): "on the road",
    ("building", "by the road"): "on a billboard",
    ("tree", "near the road"): "on the road",
    ("truck", "on the road"): "on the sidewalk",
    ("billboard", "by the road"): "on the road",
}
CONFUSED_LABEL: dict[str, str] = {
    "car": "truck",
    "truck": "car",
    "pedestrian": "cyclist",
    "tree": "bush",
    "building": "house",
    "billboard": "sign",
    "poster": "billboard",
    "elephant": "rock",
    "robot": "pedestrian",
    "boat": "truck",
    "airplane": "bird",
    "train": "bus",
}
HALLUCINATIONS: tuple[tuple[str, str], ...] = (
    ("stop sign", "on a billboard"),
    ("pedestrian", "on the road"),
    ("car", "on the road"),
    ("traffic light", "above the road"),
    ("dog", "on the road"),
    ("cyclist", "on the sidewalk"),
)


@dataclass(frozen=True, slots=True)
class Detected:
    """One reported object: what the perception topics serialise.

    ``track`` is the stack's tracking id: the same for every report of one object
    in one log (``"7"``), empty for a hallucination (an untracked one-off).
    """

    label: str
    predicate: str
    box: tuple[float, float, float, float]
    score: float
    anomaly: str | None = None
    track: str = ""

    @property
    def phrase(self) -> str:
        """The open-vocabulary query phrase a stack like OWL-ViT logs as the class."""
        return f"{self.label} {self.predicate}".strip()

    def as_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "label": self.label,
            "predicate": self.predicate,
            "box": [float(v) for v in self.box],
            "score": self.score,
        }
        if self.track:
            out["track_id"] = self.track
        return out


def exact_perception(seen: Sequence[Seen], tracks: dict[int, str] | None = None) -> list[Detected]:
    """Every perceivable object, near to far, with its drawn (clipped) box.

    ``tracks`` (one dict per log, filled here) numbers objects in the order they are
    first reported, so an object keeps its track id while it stays in view.
    """
    tracks = {} if tracks is None else tracks
    out = []
    for item in sorted(seen, key=lambda s: s.depth):
        if item.clipped is None:
            continue
        h = item.clipped[3] - item.clipped[1]
        score = round(0.72 + 0.26 * min(1.0, h / 60.0), 3)
        track = tracks.setdefault(id(item.thing), str(len(tracks) + 1))
        out.append(
            Detected(
                item.thing.label,
                item.thing.predicate,
                item.clipped,
                score,
                item.thing.anomaly,
                track,
            )
        )
    return out


def noisy_perception(exact: Sequence[Detected], rng: np.random.Generator) -> list[Detected]:
    """The exact list perturbed at the documented rates (draws in a fixed order)."""
    out: list[Detected] = []
    for d in exact:
        u_drop, u_pred, u_lab = rng.random(3)
        jit = rng.normal(0.0, 1.0, 5)
        if u_drop < DROP_P:
            continue
        predicate = (
            WRONG_PREDICATE.get((d.label, d.predicate), d.predicate)
            if u_pred < PREDICATE_SWAP_P
            else d.predicate
        )
        label = CONFUSED_LABEL.get(d.label, d.label) if u_lab < LABEL_SWAP_P else d.label
        bw, bh = d.box[2] - d.box[0], d.box[3] - d.box[1]
        box = _clip(
            (
                d.box[0] + jit[0] * BOX_JITTER * bw,
                d.box[1] + jit[1] * BOX_JITTER * bh,
                d.box[2] + jit[2] * BOX_JITTER * bw,
                d.box[3] + jit[3] * BOX_JITTER * bh,
            )
        )
        score = round(float(np.clip(d.score + jit[4] * SCORE_JITTER, 0.3, 0.99)), 3)
        out.append(Detected(label, predicate, box, score, d.anomaly, d.track))
    u_hal = rng.random()
    pick = int(rng.integers(len(HALLUCINATIONS)))
    cx, cy, size = rng.uniform(20, W - 20), rng.uniform(60, H - 40), rng.uniform(8, 30)
    if u_hal < HALLUCINATE_P:
        label, predicate = HALLUCINATIONS[pick]
        box = _clip((cx - size / 2, cy - size, cx + size / 2, cy + size))
        out.append(Detected(label, predicate, box, round(float(rng.uniform(0.3, 0.6)), 3)))
    return out


def _clip(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = box
    x0, x1 = sorted((min(max(x0, 0.0), W), min(max(x1, 0.0), W)))
    y0, y1 = sorted((min(max(y0, 0.0), H), min(max(y1, 0.0), H)))
    return round(x0, 1), round(y0, 1), round(x1, 1), round(y1, 1)


__all__ = [
    "HALLUCINATIONS",
    "NOISE_RATES",
    "WRONG_PREDICATE",
    "Detected",
    "exact_perception",
    "noisy_perception",
]
