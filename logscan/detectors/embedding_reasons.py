"""The embedding detector's reasons, in a reviewer's words: which object phrases are far
from every nominal one (and from which nominal phrase, or which ordinary background class),
how the lane weighed them, and which unfamiliar object resembles a task target more than
the target's other colours do. :meth:`EmbeddingDetector.explain` picks one per description.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np

from logscan.detectors.text import (
    DISTANCE_DECIMALS,
    TextEncoder,
    knn_distance,
    object_text,
    scene_text,
)
from logscan.records import Reason, SceneDescription, SceneObject

#: At most this many object reasons per description (the most distant first).
MAX_REASONS = 5


class TargetHead(NamedTuple):
    """The target score's view of one description: its task ``targets``, the candidate
    objects (a logged colour, not a task object) with their texts and novelty, the indices
    of the ``novel`` ones (novelty above ``novelty_gate``) and each target's contrast for
    those (targets x novel objects; no columns where none is novel)."""

    targets: tuple[str, ...]
    objs: list[SceneObject]
    texts: list[str]
    nov: np.ndarray
    novel: list[int]
    contrast: np.ndarray


class Explained(Protocol):
    """What the reasons read of a fitted embedding detector
    (:class:`~logscan.detectors.embedding.EmbeddingDetector`)."""

    @property
    def name(self) -> str: ...

    offset_: float
    level: str
    k_scene: int
    novelty_gate: float
    object_texts_: list[str]
    object_bank_: np.ndarray
    background_texts_: list[str]
    background_bank_: np.ndarray
    scene_texts_: list[str]
    scene_bank_: np.ndarray

    def encoder(self) -> TextEncoder: ...

    def object_novelty(self, texts: Sequence[str], background: bool = False) -> np.ndarray: ...

    def relevance(self, objects: Sequence[SceneObject]) -> np.ndarray: ...

    def target_head(self, desc: SceneDescription) -> TargetHead: ...


def _num(x: float) -> str:
    return f"{x:.3g}"


def _nearest(
    det: Explained, texts: Sequence[str], bank: np.ndarray, names: Sequence[str]
) -> list[str | None]:
    """The nominal text nearest to each of ``texts`` in a bank (None for an empty bank)."""
    if not texts or bank.shape[0] == 0:
        return [None] * len(texts)
    sims = det.encoder().encode(list(texts)).astype(np.float64) @ bank.T.astype(np.float64)
    return [names[j] for j in np.argmax(sims, axis=1)]


def novelty_reasons(det: Explained, desc: SceneDescription) -> list[Reason]:
    """Object reasons (level ``object``/``both``) and a scene reason (``scene``/``both``)."""
    off = det.offset_
    out: list[Reason] = []
    if det.level in ("object", "both") and desc.objects:
        texts = [object_text(o) for o in desc.objects]
        raw = det.object_novelty(texts, background=True)
        weight = det.relevance(desc.objects)
        dist = raw * weight
        nominal_dist = det.object_novelty(texts)
        near = _nearest(det, texts, det.object_bank_, det.object_texts_)
        bg_near = _nearest(det, texts, det.background_bank_, det.background_texts_)
        order = [int(j) for j in np.argsort(-dist, kind="stable")]
        # In object mode the score is the largest distance: every object above the
        # threshold would flag the frame alone. Otherwise name the largest contributor.
        over = [j for j in order if dist[j] > off] or order[:1]
        for j in over[:MAX_REASONS]:
            if raw[j] < nominal_dist[j] and bg_near[j] is not None:
                text = (
                    f'"{texts[j]}" — {_num(raw[j])} from the ordinary "{bg_near[j]}" '
                    f'(background vocabulary; nearest nominal "{near[j]}")'
                )
            elif near[j] is None:
                text = f'"{texts[j]}": no nominal object phrases to compare with'
            else:
                text = f'"{texts[j]}" — {_num(raw[j])} from nearest nominal "{near[j]}"'
            if weight[j] < 0.995:  # a weight that prints as 1 is not worth a word
                text += f", weighed {_num(weight[j])} off the ego lane (score {_num(dist[j])})"
            text += f", threshold {_num(off)}"
            out.append(
                Reason(
                    det.name,
                    text,
                    float(dist[j]),
                    off,
                    phrase=texts[j],
                    nearest=near[j],
                    box=desc.objects[j].box,
                )
            )
    if det.level in ("scene", "both"):
        scene = scene_text(desc)
        emb = det.encoder().encode([scene])
        dist_s = float(knn_distance(emb, det.scene_bank_, det.k_scene)[0])
        near_s = _nearest(det, [scene], det.scene_bank_, det.scene_texts_)[0]
        part = " (added to the object distance)" if det.level == "both" else ""
        out.append(
            Reason(
                det.name,
                f'scene "{scene}" — {_num(dist_s)} from nearest nominal scene "{near_s}"{part}, '
                f"threshold {_num(off)}",
                dist_s,
                off,
                phrase=scene,
                nearest=near_s,
            )
        )
    return out


def target_reasons(det: Explained, desc: SceneDescription) -> list[Reason]:
    """The unfamiliar objects that resemble a task target more than its other colours do."""
    off = det.offset_
    targets, objs, texts, nov, novel, contrast = det.target_head(desc)
    if not targets or not desc.objects:
        return []
    if not novel:
        return [
            Reason(
                det.name,
                f"no object unlike the nominal ones (novelty above {_num(det.novelty_gate)}) "
                f"besides the task's {', '.join(targets)}: score 0, threshold {_num(off)}",
                0.0,
                off,
            )
        ]
    near = _nearest(det, [texts[j] for j in novel], det.object_bank_, det.object_texts_)
    best = np.round(np.clip(contrast.max(axis=0), 0.0, None), DISTANCE_DECIMALS)
    which = contrast.argmax(axis=0)
    order = [int(j) for j in np.argsort(-best, kind="stable")]
    over = [j for j in order if best[j] > off] or order[:1]
    out = []
    for j in over[:MAX_REASONS]:
        target, text = targets[int(which[j])], texts[novel[j]]
        out.append(
            Reason(
                det.name,
                f'"{text}" resembles the task target "{target}" by {_num(float(best[j]))} more '
                f"than the same noun in other colours (nearest nominal "
                f'"{near[j]}", novelty {_num(float(nov[novel[j]]))}), threshold {_num(off)}',
                float(best[j]),
                off,
                phrase=text,
                nearest=near[j],
                target=target,
                box=objs[novel[j]].box,
            )
        )
    return out


__all__ = ["MAX_REASONS", "Explained", "TargetHead", "novelty_reasons", "target_reasons"]
