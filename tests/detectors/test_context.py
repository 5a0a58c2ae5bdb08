"""Combinations nominal data never shows: unseen pairs and unseen states (``detectors.context``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logscan.detectors.context import CombinationDetector, StateDetector, state_of
from logscan.records import SceneDescription, SceneObject

BOX = (10.0, 10.0, 30.0, 50.0)


def obj(label: str, predicate: str = "", **attrs: str) -> SceneObject:
    return SceneObject(label, predicate, BOX, 0.9, attrs)


def scene(*objs: SceneObject) -> SceneDescription:
    return SceneDescription(objs, "annotations")


def nominal() -> tuple[list[SceneDescription], list[str]]:
    """Four logs of junction frames: an officer only ever at a red light; cones stand still,
    people walk; people cross the ego lane and wait at the kerb."""
    frames, groups = [], []
    for log in range(4):
        for _k in range(12):
            frames += [
                scene(obj("police officer signalling stop"), obj("red traffic light"), obj("tree")),
                scene(obj("green traffic light"), obj("car", "ahead in the lane"), obj("bus")),
                scene(
                    obj("traffic cone", motion="static", lane="right of the road"),
                    obj("pedestrian", motion="moving", lane="right of the road"),
                    obj("pedestrian", motion="moving", lane="ego lane"),
                    obj("pedestrian", motion="static", lane="left of the road"),
                    obj("car", motion="static", lane="ego lane"),
                ),
            ]
            groups += [f"log{log}"] * 3
    return frames, groups


@pytest.fixture(scope="module")
def det() -> CombinationDetector:
    frames, groups = nominal()
    return CombinationDetector().fit(frames, groups=groups)


@pytest.fixture(scope="module")
def states() -> StateDetector:
    frames, groups = nominal()
    return StateDetector().fit(frames, groups=groups)


def test_an_unseen_pair_of_familiar_things_is_flagged_and_a_seen_one_is_not(
    det: CombinationDetector,
) -> None:
    unseen = scene(obj("police officer signalling stop"), obj("green traffic light"))
    seen = scene(obj("police officer signalling stop"), obj("red traffic light"))
    s_unseen, s_seen = det.score_samples([unseen, seen])
    assert s_seen == 0.0
    assert s_unseen > det.offset_ >= 0.085
    (reason,) = det.explain([unseen])[0]
    assert reason.detector == "combination" and reason.score == s_unseen
    assert '"green traffic light" together with "police officer signalling stop"' in reason.text
    assert "no nominal frame has this pair" in reason.text and "red traffic light" in reason.text


def test_only_things_that_control_traffic_are_paired(det: CombinationDetector) -> None:
    # a tree never seen beside the officer: familiar things, but a tree controls nothing
    (s,) = det.score_samples([scene(obj("police officer signalling stop"), obj("bus"))])
    assert s == 0.0
    assert (
        det.reactivity(["green traffic light", "tree"]).tolist()[0]
        > 0.5
        > det.reactivity(["tree"])[0]
    )
    # a class name that carries its place: what it is decides, not "by the road"
    assert det.reactivity(["lamp post by the road"])[0] > 0.5 > det.reactivity(["lamp post"])[0]
    frames, groups = nominal()
    frames += [scene(obj("lamp post by the road"), obj("tree"))] * 8  # familiar, never paired
    with_lamps = CombinationDetector().fit(frames, groups=[*groups, *["log0"] * 8])
    lamp = scene(obj("police officer signalling stop"), obj("lamp post by the road"))
    assert with_lamps.score_samples([lamp]).tolist() == [0.0]


def test_road_furniture_that_assigns_no_right_of_way_is_not_paired() -> None:
    # MiniLM puts "traffic cone" 0.66 near "traffic light": above the gate, yet a cone by
    # the road tells no one when to go, and no fitting drive shows one beside a light
    frames, groups = nominal()
    frames += [scene(obj("red traffic light"), obj("stop sign"))] * 8
    det = CombinationDetector().fit(frames, groups=[*groups, *["log0"] * 8])
    cone = scene(obj("traffic cone by the road"), obj("green traffic light"))
    sign = scene(obj("stop sign"), obj("green traffic light"))  # a control: still a pair
    assert det.reactivity(["traffic cone"])[0] == 0.0
    s_cone, s_sign = det.score_samples([cone, sign])
    assert s_cone == 0.0 and s_sign > det.offset_
    # without the passive classes the cone takes part, and the pair is unseen
    loose = CombinationDetector(passive=[]).fit(frames, groups=[*groups, *["log0"] * 8])
    assert loose.reactivity(["traffic cone"])[0] > 0.5
    assert loose.score_samples([cone])[0] > loose.offset_


def test_near_pairs_count_as_seen_and_a_new_thing_is_left_to_the_embedding_detector(
    det: CombinationDetector,
) -> None:
    # another wording of a seen pair: nearer than the wording noise, not flagged
    reworded = scene(obj("police officer signalling stop"), obj("red traffic lights"))
    # a thing no nominal frame shows scores no more with a familiar one than alone
    new_thing = scene(obj("giraffe"), obj("green traffic light"))
    assert (det.decision_function([reworded, new_thing]) <= 0).all()


def test_a_familiar_thing_in_a_state_nominal_data_never_shows_it_in_is_flagged(
    states: StateDetector,
) -> None:
    det = states
    walking_cone = scene(obj("traffic cone", motion="moving", lane="right of the road"))
    standing_cone = scene(obj("traffic cone", motion="static", lane="right of the road"))
    person_in_lane = scene(obj("pedestrian", motion="static", lane="ego lane"))
    waiting = scene(obj("pedestrian", motion="static", lane="left of the road"))
    unknown = scene(obj("traffic cone"))  # no motion derived: no state to judge
    s = det.score_samples([walking_cone, standing_cone, person_in_lane, waiting, unknown])
    assert s[1] == s[3] == s[4] == 0.0
    assert s[0] > det.offset_ and s[2] > det.offset_
    text = det.explain([walking_cone])[0][0].text
    assert '"traffic cone" moving: ' in text and '"pedestrian"' in text


def test_a_state_is_judged_for_what_a_thing_is_in_any_wording() -> None:
    # nominal people cross the lane in one wording; one stands in it in another wording
    frames = [
        scene(obj("person on the crosswalk in front of the car", motion="moving", lane="ego lane")),
        scene(obj("person waiting at the kerb", motion="static", lane="right of the road")),
    ] * 12
    det = StateDetector(persist_s=0.0).fit(frames, groups=[f"log{i % 4}" for i in range(24)])
    standing = scene(obj("person in the driving lane ahead", motion="static", lane="ego lane"))
    crossing = scene(obj("pedestrian crossing the road", motion="moving", lane="ego lane"))
    s_stand, s_cross = det.score_samples([standing, crossing])
    assert s_stand > det.offset_ and s_cross <= det.offset_
    text = det.explain([standing])[0][0].text
    assert text.startswith('"person" ("person in the driving lane ahead") static, in the ego lane')


def test_the_threshold_comes_from_held_out_nominal_logs_and_round_trips(
    det: CombinationDetector, tmp_path: Path
) -> None:
    assert det.n_calibration_ == len(nominal()[0])  # every log held out once
    assert det.offset_ == 0.085  # the floor: every held-out log scores 0
    det.save(tmp_path / "ctx")
    back = CombinationDetector.load(tmp_path / "ctx")
    probe = [scene(obj("police officer signalling stop"), obj("green traffic light"))]
    np.testing.assert_array_equal(back.score_samples(probe), det.score_samples(probe))
    assert back.state_names_ == det.state_names_ and len(back.state_members_) == len(
        det.state_names_
    )


def test_two_things_of_one_class_are_not_a_combination(det: CombinationDetector) -> None:
    two_lights = scene(
        obj("red traffic light", "above the road"), obj("red traffic light", "on the truck")
    )
    assert det.score_samples([two_lights]).tolist() == [0.0]
    # one kind in two wordings: a stack that logs the situation in its class names
    # (cones on a truck bed "ahead in the lane", cones "by the road") pairs nothing
    cones = scene(obj("traffic cone ahead in the lane"), obj("traffic cone by the road"))
    (reason,) = det.explain([cones])[0]
    assert det.score_samples([cones]).tolist() == [0.0]
    assert "no familiar combination" in reason.text


def test_the_detect_cache_key_holds_the_motion_the_state_detector_reads() -> None:
    from logscan.pipeline.stages import DetectItem, DetectStage

    standing = scene(obj("traffic cone", motion="static", lane="right of the road"))
    walking = scene(obj("traffic cone", motion="moving", lane="right of the road"))
    plain = scene(obj("traffic cone"))
    # the LLM sees the same text: one answer; a text detector reads the motion: two scores
    assert standing.digest() == walking.digest() == plain.digest()
    assert (
        len({standing.detector_digest(), walking.detector_digest(), plain.detector_digest()}) == 3
    )
    assert plain.detector_digest() == plain.digest()  # no motion: the key of before
    # and for how long, and where: the state is judged once held, in the ego lane or not
    moment = scene(obj("pedestrian", motion="static", lane="ego lane", static_s="0.5"))
    held = scene(obj("pedestrian", motion="static", lane="ego lane", static_s="5.0"))
    kerb = scene(obj("pedestrian", motion="static", lane="right of the road", static_s="5.0"))
    assert moment.digest() == held.digest() == kerb.digest()
    assert len({d.detector_digest() for d in (moment, held, kerb)}) == 3
    stage = DetectStage.__new__(DetectStage)
    stage.kind = "text"
    item = lambda d: DetectItem(None, d)  # type: ignore[arg-type]  # noqa: E731
    assert stage.content(item(standing)) != stage.content(item(walking))


def test_a_state_counts_once_held_and_a_momentary_one_is_not_judged() -> None:
    # nominal: people cross the ego lane; the box noise calls one static for a frame pair
    frames, groups = [], []
    for log in range(4):
        for k in range(12):
            crossing, held_s = ("static", "0.5") if k == 5 else ("moving", f"{0.5 * k:.1f}")
            frames.append(
                scene(
                    obj(
                        "pedestrian", motion=crossing, lane="ego lane", **{f"{crossing}_s": held_s}
                    ),
                    obj("traffic cone", motion="static", lane="right of the road", static_s="9.0"),
                )
            )
            groups.append(f"log{log}")
    det = StateDetector(persist_s=2.0).fit(frames, groups=groups)
    held = scene(obj("pedestrian", motion="static", lane="ego lane", static_s="6.0"))
    moment = scene(obj("pedestrian", motion="static", lane="ego lane", static_s="0.5"))
    s_held, s_moment = det.score_samples([held, moment])
    # the momentary static crossing was not learned as a state, so standing there is unseen
    assert s_held > det.offset_ and s_moment == 0.0
    # without persistence the noise frame made "static, ego lane" a nominal state
    loose = StateDetector(persist_s=0.0).fit(frames, groups=groups)
    assert loose.score_samples([held])[0] == 0.0
    assert state_of(held.objects[0], 2.0) == "static, in the ego lane"
    assert state_of(moment.objects[0], 2.0) is None
    assert state_of(obj("cone", motion="carried"), 2.0) == "carried"  # the host's motion
    # a carried verdict is box noise too until held (a car beside a truck for a second)
    assert state_of(obj("car", motion="carried", carried_s="0.5"), 2.0) is None
    assert state_of(obj("car", motion="carried", carried_s="2.5"), 2.0) == "carried"
    with pytest.raises(Exception, match="persist_s"):
        StateDetector(persist_s=-1.0)
