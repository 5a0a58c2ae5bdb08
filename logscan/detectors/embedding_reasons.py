"""Why the embedding detector scored a description as it did, in a reviewer's words.

Novelty: each object phrase far from every nominal phrase, its kNN distance (the
number the score is made of), the nearest nominal phrase and the threshold, e.g.
``"elephant: walking on the road" — 0.43 from nearest nominal "pedestrian: on the
sidewalk", threshold 0.05``. Target resemblance (manipulation): the unfamiliar object
that looks like the task's target, and by how much more than like the same noun in
another colour (nominal or basic).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from logscan.detectors.text import (
    DISTANCE_DECIMALS,
    knn_distance,
    names_target,
    object_text,
    scene_text,
    task_targets,
)
from logscan.records import Reason, SceneDescription

if TYPE_CHECKING:
    from logscan.detectors.embedding import EmbeddingDetector

#: At most this many object reasons per description (the most distant first).
MAX_REASONS = 5


def _num(x: float) -> str:
    return f"{x:.3g}"


def explain_novelty(det: EmbeddingDetector, desc: SceneDescription) -> list[Reason]:
    """Object reasons (level ``object``/``both``) and a scene reason (``scene``/``both``)."""
    off = det.offset_
    out: list[Reason] = []
    if det.level in ("object", "both") and desc.objects:
        texts = [object_text(o) for o in desc.objects]
        raw = det.object_novelty(texts, background=True)
        weight = det.relevance(desc.objects)
        dist = raw * weight
        nominal_dist = det.object_novelty(texts)
        near = det.nearest(texts, det.object_bank_, det.object_texts_)
        bg_near = det.nearest(texts, det.background_bank_, det.background_texts_)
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
        near_s = det.nearest([scene], det.scene_bank_, det.scene_texts_)[0]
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


def explain_target(det: EmbeddingDetector, desc: SceneDescription) -> list[Reason]:
    """The unfamiliar objects that resemble a task target more than its other colours do."""
    off = det.offset_
    targets = task_targets(desc.context)
    if not targets or not desc.objects:
        return []
    objs = [o for o in desc.objects if not any(names_target(o.label, t) for t in targets)]
    texts = [object_text(o) for o in objs]
    nov = det.object_novelty(texts) if texts else np.zeros(0)
    novel = [j for j in range(len(texts)) if nov[j] > det.novelty_gate]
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
    emb = det.encoder().encode([texts[j] for j in novel]).astype(np.float64)
    near = det.nearest([texts[j] for j in novel], det.object_bank_, det.object_texts_)
    contrast = np.stack([det._contrast(emb, t) for t in targets])  # (targets, novel objects)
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


__all__ = ["MAX_REASONS", "explain_novelty", "explain_target"]
