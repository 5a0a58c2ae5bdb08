"""Association without logged ids: tracks by class, overlap and predicted place
(``describe.association``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from ground_world import CAM, CAM_H, HORIZON, F, H, W, World, context, objects, project

from logscan.describe.association import associate, static_predicted, with_tracks
from logscan.describe.relations import RelationsDescriber, RelationsOptions
from logscan.describe.tracking import TrackState
from logscan.records import Frame, SceneDescription, SceneObject


def test_association_keeps_identities_by_class_and_overlap_not_by_order() -> None:
    prev = {"~1": ("car", (10.0, 50, 40, 70)), "~2": ("car", (100.0, 50, 130, 70))}
    cur = [("car", (104.0, 51, 134, 71)), ("car", (12.0, 50, 42, 70)), ("bus", (10.0, 50, 40, 70))]
    assert associate(prev, cur) == ["~2", "~1", None]  # the bus never continues a car
    # a jump of many box heights starts a new track
    assert associate(prev, [("car", (160.0, 10, 190, 30))]) == [None]


def test_with_tracks_names_new_tracks_by_birth_and_never_replaces_a_logged_id() -> None:
    state = TrackState(0, boxes={"~0.0": ("car", (10.0, 50, 40, 70))})
    objs = (
        SceneObject("car", "", (11.0, 50, 41, 70)),
        SceneObject("tree", "", (150.0, 10, 170, 60)),
        SceneObject("bus", "", (60.0, 40, 90, 70), track_id="77"),
    )
    out = with_tracks(objs, state, 1_500_000_000)
    assert [o.track_id for o in out] == ["~0.0", "~1500.1", "77"]
    assert out[0].attributes["track_source"] == "associated"
    assert "track_source" not in out[2].attributes
    assert with_tracks(objs, None, 7_000_000)[0].track_id == "~7.0"


def _relate_stripped(
    frames: list[Frame], descs: list[SceneDescription], **opts: float
) -> tuple[list[SceneDescription], list[list[str]]]:
    """``descs`` related without their (logged) ids, and the logged ids, frame by frame."""
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4, **opts)  # type: ignore[arg-type]
    stage.source = None  # type: ignore[assignment]
    truth = [[o.track_id or "" for o in d.objects] for d in descs]
    stripped = [
        replace(d, objects=tuple(replace(o, track_id=None) for o in d.objects)) for d in descs
    ]
    return stage.relate(frames, stripped, context()), truth


def _switches(out: list[SceneDescription], truth: list[list[str]]) -> list[tuple[str, str]]:
    """(before, after) logged ids wherever an associated track went on with another object."""
    held: dict[str, str] = {}
    bad = []
    for d, ids in zip(out, truth, strict=True):
        for o, logged in zip(d.objects, ids, strict=True):
            assert o.track_id is not None
            if held.get(o.track_id, logged) != logged:
                bad.append((held[o.track_id], logged))
            held[o.track_id] = logged
    return bad


def _world_sequence(
    world: World, ego_speed: float, n: int, labels: dict[str, str]
) -> tuple[list[Frame], list[SceneDescription]]:
    img = np.zeros((H, W, 3), np.uint8)
    frames, descs = [], []
    for k in range(n):
        t = 0.5 * k
        boxes = {
            tid: b
            for tid, b in world.boxes(t, ego_speed).items()
            if b[3] - HORIZON > 0 and b[0] > 0 and b[2] < W - 1 and b[3] < H - 1
        }
        frames.append(Frame("log", "/cam", int(t * 1e9), img, f"d{k}"))
        descs.append(SceneDescription(objects(boxes, labels, ids=True), "annotations"))
    return frames, descs


def test_two_people_crossing_each_others_path_keep_their_own_tracks() -> None:
    # the ego car waits; two people cross the road in opposite directions at one depth, so
    # their boxes meet and part: the nearest box swaps them, their velocity does not
    world = World(
        {
            "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
            "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
            "left": (-4.0, 9.0, 0.5, 1.7, 1.4, 0.0),
            "right": (4.0, 9.0, 0.5, 1.7, -1.4, 0.0),
        }
    )
    labels = {"tree": "tree", "lamp": "lamp post", "left": "pedestrian", "right": "pedestrian"}
    out, truth = _relate_stripped(*_world_sequence(world, 0.0, 12, labels))
    assert _switches(out, truth) == []
    walkers = [o for d in out for o in d.objects if o.label == "pedestrian"]
    assert len({o.track_id for o in walkers}) == 2
    # and each is moving throughout, never "standing" where the two met
    assert {o.attributes.get("motion") for o in walkers} <= {"moving", None}


def test_a_row_of_cones_driven_past_is_not_one_cone_stepping_back_each_frame() -> None:
    # cones 3 m apart, the car 3 m on between described frames: each cone takes the last
    # one's place in the image, and only the ego motion tells them apart
    things = {
        "tree": (-5.0, 40.0, 1.5, 4.0, 0.0, 0.0),
        "lamp": (4.5, 34.0, 0.3, 4.5, 0.0, 0.0),
        "bin": (-4.5, 30.0, 0.6, 1.0, 0.0, 0.0),
        "hydrant": (4.0, 38.0, 0.4, 0.7, 0.0, 0.0),
    }
    things |= {f"cone{j}": (2.5, 22.0 + 3.0 * j, 0.4, 0.7, 0.0, 0.0) for j in range(3)}
    labels = {k: "traffic cone" if k.startswith("cone") else k for k in things}
    out, truth = _relate_stripped(*_world_sequence(World(things), 6.0, 8, labels))
    cones = [
        (o, t)
        for d, ids in zip(out[2:], truth[2:], strict=True)  # the first pair has no ego motion
        for o, t in zip(d.objects, ids, strict=True)
        if t.startswith("cone")
    ]
    assert len(cones) >= 6
    assert [s for s in _switches(out[1:], truth[1:]) if s[0].startswith("cone")] == []
    assert all(o.attributes.get("motion") != "moving" for o, _t in cones)


def test_static_prediction_is_where_the_ego_motion_carries_a_still_thing() -> None:
    b0, b1 = project(3.0, 20.0, 0.4, 0.7), project(3.0, 17.0, 0.4, 0.7)
    kappa = 3.0 / (F * CAM_H)  # 3 m of ego motion
    assert static_predicted(b0, kappa, CAM) == pytest.approx(b1, abs=1e-6)
    assert static_predicted(project(3.0, 4.0, 0.4, 0.7), kappa * 2, CAM) is None  # passed
    assert static_predicted((10.0, 10.0, 20.0, 40.0), kappa, CAM) is None  # above the horizon
