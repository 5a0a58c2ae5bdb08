"""What a perceived thing is and its state (``detectors.things``)."""

from __future__ import annotations

from logscan.detectors.things import fit_states, head_phrase, state_of, what_text
from logscan.records import SceneObject

BOX = (10.0, 10.0, 30.0, 50.0)


def obj(label: str, predicate: str = "", **attrs: str) -> SceneObject:
    return SceneObject(label, predicate, BOX, 0.9, attrs)


def test_a_label_keeps_its_kind_and_drops_its_situation() -> None:
    assert head_phrase("person in the driving lane ahead") == "person"
    assert head_phrase("police officer signalling stop") == "police officer"
    assert head_phrase("tall street tree on the grass verge") == "tall street tree"
    assert head_phrase("orange traffic cone standing on the road") == "orange traffic cone"
    assert head_phrase("red traffic light") == "red traffic light"
    assert head_phrase("building") == "building"  # the first word is always the thing
    assert head_phrase("traffic cone ahead in the lane") == "traffic cone"
    assert head_phrase("lamp post by the road") == "lamp post"


def test_what_an_object_is_leaves_the_relations_out_and_state_needs_motion() -> None:
    o = SceneObject(
        "traffic light", "showing green, on the truck", BOX, 0.9, {"relations": "on the truck"}
    )
    assert what_text(o) == "traffic light showing green"
    assert state_of(o) is None
    assert state_of(obj("cone", motion="carried", lane="ego lane")) == "carried, in the ego lane"
    # off the ego lane, left or right, near or far: the motion alone is the state
    assert state_of(obj("cone", motion="static", lane="left lane")) == "static"
    in_lane = obj("pedestrian", motion="moving", lane="in the ego lane")
    assert fit_states(in_lane) == ("moving, in the ego lane", "moving")
