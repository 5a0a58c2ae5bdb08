"""Shape resemblance for label-only table-top perception (``detectors.resemblance``)."""

from __future__ import annotations

import pytest

from logscan.detectors.resemblance import ResemblanceDetector, class_of, colour_known, names_class
from logscan.records import SceneDescription, SceneObject

CTX = {"task": "put the red blocks in the blue bowl", "block_color": "red", "bowl_color": "blue"}


def frame(*labels: str, context: dict[str, str] = CTX) -> SceneDescription:
    objs = tuple(
        SceneObject(w, "", (10.0 * k, 0.0, 10.0 * k + 8, 8.0), 0.9) for k, w in enumerate(labels)
    )
    return SceneDescription(objs, "annotations", context)


@pytest.fixture(scope="module")
def det() -> ResemblanceDetector:
    nominal = [frame("block", "block", "bowl", "bowl") for _ in range(24)]
    return ResemblanceDetector().fit(nominal, groups=[f"ep{i // 8}" for i in range(24)])


def test_a_colourless_container_is_flagged_and_neutral_objects_are_not(
    det: ResemblanceDetector,
) -> None:
    s = det.score_samples(
        [frame("block", "bowl", "mug"), frame("block", "bowl", "stapler"), frame("block", "bowl")]
    )
    assert s[2] == 0.0 and s[1] <= det.offset_ < s[0]
    (reason,) = det.explain([frame("block", "bowl", "mug")])[0]
    assert '"mug" (no colour logged) resembles the task\'s "bowl"' in reason.text
    assert 'than like "block"' in reason.text and reason.target == "bowl"


def test_task_objects_coloured_objects_and_frames_without_a_task_are_not_scored(
    det: ResemblanceDetector,
) -> None:
    no_task = frame("mug", context={})
    coloured = frame("block", "bowl", "blue mug")  # the embedding detector's target score judges it
    # a stack that logs colours for the task's objects: a colourless thing there is not
    # label-only perception (it is the embedding detector's, as above)
    mixed = frame("red block", "blue bowl", "mug")
    tasky = frame("blocks", "red block", "blue bowls")
    assert det.score_samples([no_task, coloured, tasky, mixed]).tolist() == [0.0] * 4
    assert "no unfamiliar object" in det.explain([tasky])[0][0].text


def test_the_threshold_is_at_least_the_wording_noise() -> None:
    det = ResemblanceDetector(threshold_floor=0.085).fit(
        [frame("block", "bowl") for _ in range(8)], groups=["a"] * 4 + ["b"] * 4
    )
    assert det.calibrated_threshold_ == 0.0 and det.offset_ == 0.085


def test_words() -> None:
    assert class_of("Green bowls") == "bowls" and class_of("grey mug") == "mug"
    assert colour_known(SceneObject("mug", attributes={"description": "a red mug"}))
    assert not colour_known(SceneObject("mug"))
    assert names_class("red blocks", "block") and not names_class("blockade", "block")
