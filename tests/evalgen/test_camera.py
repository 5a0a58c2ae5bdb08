"""The contextual drives' world: boxes are projections of world objects through one camera."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "evalgen"))

from logscan_evalgen.camera import CAM_H, Y_H, CtxDrive, F, Speed, still  # noqa: E402
from logscan_evalgen.ctxkinds import CONE, SIZE, TREE  # noqa: E402
from logscan_evalgen.world import drives  # noqa: E402


def _drive(name: str) -> CtxDrive:
    d = next(d for d in drives() if d.name.endswith(name))
    assert isinstance(d, CtxDrive)
    return d


def _inside_image(b: tuple[float, float, float, float]) -> bool:
    return b[0] > 0 and b[1] > 0 and b[2] < 191 and b[3] < 127


def test_speed_profile_stops_and_starts_and_integrates_exactly() -> None:
    ego = Speed(((0.0, 9.0), (8.0, 9.0), (12.0, 0.0), (24.0, 0.0), (29.0, 9.0)))
    assert ego.z(8.0) == pytest.approx(72.0) and ego.z(12.0) == pytest.approx(90.0)
    assert ego.z(20.0) == pytest.approx(90.0) and ego.v(20.0) == 0.0
    assert ego.z(31.0) == pytest.approx(90.0 + 22.5 + 18.0)


def test_a_box_is_the_projection_of_the_objects_extent() -> None:
    ego = Speed(((0.0, 0.0),))
    tree = still("1", TREE, 2.0, 6.0, 4.0, 20.0)
    near = still("2", CONE, *SIZE["traffic cone"], 0.0, 1.5)  # nearer than 2 m: dropped
    far = still("3", CONE, *SIZE["traffic cone"], 0.0, 40.0)  # 1.5 px wide: dropped
    d = CtxDrive("t", "fit", "labels", "json", 1, 1.0, ego, (tree, near, far), "nominal", True, 0)
    (s,) = d.seen(0.0)
    assert s.actor is tree and s.velocity == (0.0, 0.0)
    x0, y0, x1, y1 = s.box
    assert (x0, x1) == pytest.approx((96 + F * 3.0 / 20, 96 + F * 5.0 / 20), abs=0.06)
    assert y1 == pytest.approx(Y_H + F * CAM_H / 20, abs=0.06)
    assert y1 - y0 == pytest.approx(F * 6.0 / 20, abs=0.1)


def test_static_boxes_follow_the_ego_motion_and_moving_ones_their_own() -> None:
    """(s - 1) / (y_bottom - y_h) = (ego travel - object travel) / (f * 1.4) for every ground
    object: the ego's v dt / (f * 1.4) for a static one; a walker along the kerb deviates."""
    d = _drive("junction_01")
    static = moving = 0
    for k in range(5, 75, 5):  # 0.5 s apart while cruising
        t0, t1 = k / 10, (k + 5) / 10
        a = {s.actor.track: s for s in d.seen(t0)}
        b = {s.actor.track: s for s in d.seen(t1)}
        ego = d.ego.z(t1) - d.ego.z(t0)
        assert ego > 4.0
        for tr in a.keys() & b.keys():
            s0, s1 = a[tr], b[tr]
            if s0.actor.elevation or s0.actor.carrier or s0.actor.t_out < t1:
                continue
            if not (_inside_image(s0.box) and _inside_image(s1.box)):
                continue
            h0, h1 = s0.box[3] - s0.box[1], s1.box[3] - s1.box[1]
            if h0 < 6:
                continue
            ratio = (h1 / h0 - 1) / (s1.box[3] - Y_H) * F * CAM_H
            own = d.position(s0.actor, t1)[1] - d.position(s0.actor, t0)[1]
            assert ratio == pytest.approx(ego - own, abs=0.08 * max(ego, abs(ego - own))), (
                s0.kind.label
            )
            if s0.velocity == (0.0, 0.0):
                static += 1
            elif s0.kind.label == "pedestrian" and abs(s0.velocity[1]) > 1.0:
                moving += 1
                assert abs(ratio / ego - 1) > 0.1  # not what a static object does
    assert static >= 30 and moving >= 3


def test_carried_cones_ride_inside_their_truck_and_move_with_it() -> None:
    d = _drive("hn_cone_truck")
    frames = 0
    for t in d.times[::3]:
        seen = {s.actor.track: s for s in d.seen(t)}
        for s in seen.values():
            if s.actor.carrier is None:
                continue
            truck = seen[s.actor.carrier]
            tb, cb = truck.box, s.box
            assert tb[0] <= cb[0] and cb[2] <= tb[2] and tb[1] <= cb[1] and cb[3] <= tb[3]
            assert s.velocity == pytest.approx(truck.velocity)
            assert truck.velocity[1] > 4.0
            frames += 1
    assert frames > 50


def test_a_traffic_light_state_is_one_track_whose_class_changes() -> None:
    d = _drive("junction_01")
    light = next(a for a in d.actors if a.kind.label.endswith("traffic light"))
    assert [k.label for k in light.kinds] == [
        "green traffic light",
        "red traffic light",
        "green traffic light",
    ]
    assert light.kind_at(15.0).label == "red traffic light"
    assert light.kind_at(15.0).phrase("labels") == ("red traffic light", "")
    assert light.kind_at(30.0).phrase("long") == ("traffic signal showing a green light", "")
