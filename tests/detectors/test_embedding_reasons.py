"""The embedding detector's reasons (``detectors.embedding_reasons``)."""

from __future__ import annotations

from logscan.detectors import EmbeddingDetector
from logscan.detectors.embedding_reasons import MAX_REASONS, novelty_reasons, target_reasons
from logscan.records import SceneDescription, SceneObject

STREET = [
    ("car", "parked at the curb"),
    ("pedestrian", "on the sidewalk"),
    ("tree", "by the road"),
    ("traffic light", "above the road"),
    ("truck", "driving ahead"),
]
ODD = ["elephant", "sofa", "piano", "camel", "bathtub", "canoe", "wardrobe", "tractor tyre"]


def _fitted() -> EmbeddingDetector:
    scenes = [
        SceneDescription(tuple(SceneObject(*STREET[(i + k) % 5]) for k in range(3)), "t")
        for i in range(40)
    ]
    return EmbeddingDetector().fit(scenes)


def test_novelty_reasons_name_the_most_distant_objects_first_and_at_most_a_few() -> None:
    det = _fitted()
    odd = SceneDescription(tuple(SceneObject(n, "on the road") for n in ODD), "t")
    reasons = novelty_reasons(det, odd)
    assert 1 <= len(reasons) <= MAX_REASONS < len(ODD)
    scores = [r.score for r in reasons]
    assert scores == sorted(scores, reverse=True) and scores[0] > det.offset_
    assert all(
        r.nearest is not None and r.text.endswith(f"threshold {det.offset_:.3g}") for r in reasons
    )


def test_target_reasons_say_nothing_of_a_scene_without_a_task() -> None:
    det = _fitted()
    street = SceneDescription((SceneObject("car", "parked at the curb"),), "t")
    assert target_reasons(det, street) == []
