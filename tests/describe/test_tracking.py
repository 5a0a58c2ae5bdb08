"""Motion with the ego motion taken out, with logged and associated tracks (``describe.tracking``)."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from ground_world import (
    CAM,
    CAM_H,
    HORIZON,
    LABELS,
    STREET,
    F,
    H,
    W,
    World,
    context,
    objects,
    project,
)

from logscan.describe.base import DescribeContext
from logscan.describe.relations import RelationsDescriber, RelationsOptions
from logscan.describe.tracking import (
    MotionRule,
    TrackState,
    advance,
    ground_significance,
    ground_speed,
    kappa_estimate,
    motions,
)
from logscan.records import Frame, SceneDescription

RULE = MotionRule(min_px=4)


def _state(
    boxes: dict[str, tuple[float, float, float, float]], labels: dict[str, str]
) -> TrackState:
    """A camera's state after one frame at t = 0 holding ``boxes``."""
    return TrackState(
        0, boxes={k: (labels[k], b) for k, b in boxes.items()}, history=[(0, dict(boxes))]
    )


@pytest.mark.parametrize("ego_speed", [0.0, 6.0])
def test_static_objects_are_static_and_walkers_move_whatever_the_ego_speed(
    ego_speed: float,
) -> None:
    b0, b1 = STREET.boxes(0.0, ego_speed), STREET.boxes(1.0, ego_speed)
    state = _state(b0, LABELS)
    objs = objects(b1, LABELS, ids=True)
    got, kappa = motions(objs, [None] * len(objs), state, 1_000_000_000, CAM, RULE)
    motion = {o.track_id: g.get("motion") for o, g in zip(objs, got, strict=True)}
    assert motion == {
        "tree": "static",
        "lamp": "static",
        "hydrant": "static",
        "bin": "static",
        "walker": "moving",
        "crosser": "moving",
    }
    # kappa is the ego's displacement over the focal length times the camera height
    assert kappa == pytest.approx(ego_speed * 1.0 / (F * CAM_H), rel=0.2, abs=1e-4)


def test_a_lead_car_at_the_ego_speed_moves_though_its_box_stands_still() -> None:
    world = World(
        {
            "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
            "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
            "car": (0.0, 12.0, 1.8, 1.5, 0.0, 8.0),
        }
    )
    b0, b1 = world.boxes(0.0, 8.0), world.boxes(1.0, 8.0)
    assert b0["car"] == pytest.approx(b1["car"])
    state = _state(b0, {"tree": "x", "lamp": "x", "car": "x"})
    objs = objects(b1, {"tree": "x", "lamp": "x", "car": "x"}, ids=True)
    got, _ = motions(objs, [None] * 3, state, 1_000_000_000, CAM, RULE)
    assert [g["motion"] for g in got] == ["static", "static", "moving"]


def test_a_carried_object_counts_its_seconds_as_the_other_motions_do() -> None:
    # a cone riding on a lead car at the ego speed: carried for as long as the car moves
    # (static things enough for kappa throughout: with one beside the car, the two
    # disagree, and kappa's error leaves nothing near judged moving)
    world = World(
        {
            "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
            "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
            "car": (0.0, 12.0, 1.8, 1.5, 0.0, 8.0),
            "cone": (0.0, 12.0, 0.4, 0.7, 0.0, 8.0),
            "bin": (-4.5, 40.0, 0.6, 1.0, 0.0, 0.0),
            "wall": (6.0, 45.0, 3.0, 2.0, 0.0, 0.0),
        }
    )
    labels = {k: k for k in world.things}
    state, held = None, []
    for k in range(5):
        t_ns = k * 500_000_000
        objs = objects(world.boxes(k * 0.5, 8.0), labels, ids=True)
        hosts = [2 if o.track_id == "cone" else None for o in objs]
        got, _ = motions(objs, hosts, state, t_ns, CAM, RULE)
        held.append((got[3].get("motion"), got[3].get("carried_s")))
        state = advance(state, objs, got, t_ns, keep_ns=2_000_000_000)
    # counted from the frame before, as static_s and moving_s are
    assert held == [(None, None)] + [("carried", s) for s in ("0.5", "1.0", "1.5", "2.0")]


def test_held_seconds_count_up_to_hold_s_so_a_description_looks_back_a_bounded_span() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4, hold_s=1.0)
    stage.source = None  # type: ignore[assignment]
    frames, descs = _sequence(ids=True, ego_speed=0.0)
    out = stage.relate(frames, descs, context())
    hydrant = [next(o for o in d.objects if o.track_id == "hydrant") for d in out]
    assert [o.attributes.get("static_s") for o in hydrant[1:5]] == ["0.5", "1.0", "1.0", "1.0"]
    # a window task describes motion_gap_s + hold_s before its window
    assert stage.history_ns == round((stage.options.motion_gap_s + 1.0) * 1e9)


def test_kappa_needs_two_ground_objects_and_speed_is_zero_for_a_static_one() -> None:
    b0, b1 = project(6, 12, 0.5, 1), project(6, 9, 0.5, 1)
    assert kappa_estimate([(b0, b1)], CAM) is None
    got = kappa_estimate([(b0, b1), (project(-6, 20, 1, 3), project(-6, 17, 1, 3))], CAM)
    assert got is not None and ground_speed(b0, b1, got[0], 0.5, CAM) < 0.05


def test_unjudged_objects_get_no_motion_rather_than_a_guess() -> None:
    b0, b1 = STREET.boxes(0.0, 6.0), STREET.boxes(0.5, 6.0)
    state = _state({k: b for k, b in b0.items() if k != "tree"}, LABELS)
    objs = objects(b1, LABELS, ids=True)
    got, _ = motions(objs, [None] * len(objs), state, 500_000_000, CAM, RULE)
    assert got[0] == {}  # the tree has no previous box
    # too small to judge
    got, _ = motions(objs, [None] * len(objs), state, 500_000_000, CAM, MotionRule(min_px=500))
    assert all(g == {} for g in got)
    # no previous frame at all, or no camera model (a table top)
    assert motions(objs, [None] * 6, None, 1, CAM, RULE)[0] == [{}] * 6
    assert motions(objs, [None] * 6, state, 500_000_000, None, RULE)[0] == [{}] * 6


def _sequence(ids: bool, ego_speed: float = 4.0) -> tuple[list[Frame], list[SceneDescription]]:
    img = np.zeros((H, W, 3), np.uint8)
    frames, descs = [], []
    for k in range(6):
        t = 0.5 * k
        boxes = STREET.boxes(t, ego_speed)
        visible = {
            tid: b for tid, b in boxes.items() if b[3] - HORIZON > 0 and b[0] > 0 and b[2] < W - 1
        }
        t_ns = int(t * 1e9)
        frames.append(Frame("log", "/cam", t_ns, img, f"d{k}"))
        descs.append(SceneDescription(objects(visible, LABELS, ids), "annotations"))
    return frames, descs


def test_the_tracker_gives_the_motion_the_logged_ids_give() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4)
    stage.source = None  # type: ignore[assignment]
    with_ids = stage.relate(*_sequence(ids=True), context())
    without = stage.relate(*_sequence(ids=False), context())
    a = [[(o.label, o.attributes.get("motion")) for o in d.objects] for d in with_ids]
    b = [[(o.label, o.attributes.get("motion")) for o in d.objects] for d in without]
    assert a == b
    states = [m for frame in a[1:] for _label, m in frame]
    assert states.count("moving") >= 5 and states.count("static") >= 4 * 4
    assert all(o.track_id and o.track_id.startswith("~") for d in without for o in d.objects)


def test_a_static_track_counts_its_seconds_and_a_gap_starts_afresh() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4)
    stage.source = None  # type: ignore[assignment]
    frames, descs = _sequence(ids=True, ego_speed=0.0)
    out = stage.relate(frames, descs, context())
    hydrant = [next(o for o in d.objects if o.track_id == "hydrant") for d in out]
    assert [o.attributes.get("static_s") for o in hydrant[1:4]] == ["0.5", "1.0", "1.5"]
    assert all("moving_s" not in o.attributes for o in hydrant)
    # a moving track counts its seconds of motion alike
    crosser = [o for d in out for o in d.objects if o.track_id == "crosser"]
    held = [o.attributes.get("moving_s") for o in crosser if o.attributes.get("motion") == "moving"]
    assert held[:3] == ["0.5", "1.0", "1.5"], held
    # a frame more than motion_gap_s after the last one is not compared with it
    late = [replace(frames[-1], t_ns=frames[-1].t_ns + 10**10)]
    again = stage.relate(late, [descs[-1]], context())
    assert all("motion" not in o.attributes for o in again[0].objects)


def test_motion_words_put_the_motion_into_the_phrase_only_when_asked() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.source = None  # type: ignore[assignment]
    frames, descs = _sequence(ids=True, ego_speed=0.0)
    stage.options = RelationsOptions(motion_min_px=4)
    quiet = stage.relate(frames[:3], descs[:3], context())
    stage.options = RelationsOptions(motion_min_px=4, motion_words=True)
    worded = stage.relate(frames[:3], descs[:3], context())
    hydrant = next(o for o in worded[2].objects if o.track_id == "hydrant")
    crosser = next(o for o in worded[2].objects if o.track_id == "crosser")
    assert hydrant.phrase.endswith("standing still for 1.0 s") and crosser.phrase.endswith("moving")
    assert hydrant.attributes["relations"].endswith("standing still for 1.0 s")
    assert all("moving" not in o.phrase and "still" not in o.phrase for o in quiet[2].objects)


def test_on_a_logged_drive_the_tracker_agrees_with_the_logged_ids(tmp_path: Path) -> None:
    """A junction drive of the evaluation corpus (a pinhole world, ids logged): its
    descriptions related with the logged ids and with the ids removed give the same motion."""
    import sys

    root = Path(__file__).resolve().parents[2]
    sys.path.insert(0, str(root / "tools" / "evalgen"))
    from logscan_evalgen.generate import write_drive
    from logscan_evalgen.world import drives

    from logscan.describe import context_for, make_describer
    from logscan.logs import open_log, sample_frames

    drive = next(d for d in drives() if d.name.endswith("junction_01"))
    rel, _truth = write_drive(replace(drive, duration_s=20.0), tmp_path, 0)
    source = make_describer("annotations")
    with open_log(tmp_path / rel) as lg:
        cam = lg.info.topics_with_role("camera")[0].name
        frames = list(sample_frames(lg, cam, rate_hz=2.0))
        descs = source.describe(frames, context_for(lg, source))
        info = lg.info
    assert all(o.track_id for d in descs for o in d.objects)  # the drive logs ids
    stripped = [
        replace(d, objects=tuple(replace(o, track_id=None) for o in d.objects)) for d in descs
    ]
    stage = RelationsDescriber(source)
    a = stage.relate(frames, descs, DescribeContext(info))
    b = stage.relate(frames, stripped, DescribeContext(info))
    pairs = [
        (x.attributes.get("motion"), y.attributes.get("motion"))
        for da, db in zip(a, b, strict=True)
        for x, y in zip(da.objects, db.objects, strict=True)
    ]
    judged = [p for p in pairs if p[0] is not None]
    both = [(x, y) for x, y in judged if y is not None]
    assert len(judged) >= 100 and {x for x, _ in judged} >= {"static", "moving"}
    # where both judge an object they agree; the tracker judges nearly all the ids judge
    # (a dropped detection can end an associated track a frame early)
    assert sum(x == y for x, y in both) / len(both) >= 0.97, Counter(both)
    assert len(both) / len(judged) >= 0.9


def test_a_person_who_stood_in_the_lane_is_moving_from_the_first_step_off() -> None:
    # the long baseline (1.5 s) is mostly standing still; the latest frame pair is not
    img = np.zeros((H, W, 3), np.uint8)
    static = STREET.boxes(0.0, 0.0)
    frames, descs = [], []
    for k in range(10):
        t = 0.5 * k
        x = 0.0 if t <= 3.0 else 1.4 * (t - 3.0)
        jitter = 1.0 if k % 2 else -1.0  # box noise on the standing person, 2 px apart
        b = project(x, 7.0, 0.5, 1.7)
        boxes = {
            "tree": static["tree"],
            "lamp": static["lamp"],
            "bin": static["bin"],
            "person": (b[0] + jitter, b[1], b[2] + jitter, b[3]),
        }
        labels = {"tree": "tree", "lamp": "lamp post", "bin": "trash can", "person": "person"}
        frames.append(Frame("log", "/cam", int(t * 1e9), img, f"d{k}"))
        descs.append(SceneDescription(objects(boxes, labels, ids=True), "annotations"))
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4)
    stage.source = None  # type: ignore[assignment]
    out = stage.relate(frames, descs, context())
    person = [next(o for o in d.objects if o.track_id == "person") for d in out]
    motion = [o.attributes.get("motion") for o in person]
    assert motion[1:7] == ["static"] * 6  # the jitter is not a step
    assert motion[7] == "moving" and person[7].attributes["moving_s"] == "0.5"


def test_kappa_carries_its_standard_error_into_the_static_prediction_of_near_things() -> None:
    # exact pinhole boxes: every ground object gives the same kappa, and no error
    b0, b1 = STREET.boxes(0.0, 6.0), STREET.boxes(0.5, 6.0)
    pairs = [(b0[k], b1[k]) for k in ("tree", "lamp", "hydrant", "bin")]
    kappa, se = kappa_estimate(pairs, CAM)  # type: ignore[misc]
    assert kappa == pytest.approx(3.0 / (F * CAM_H), rel=0.05) and se == pytest.approx(0, abs=1e-9)
    # far boxes a pixel off scatter the estimates: the median's error is no longer 0
    off = [(a, (b[0], b[1] - 1.0, b[2], b[3])) for a, b in pairs[2:]]
    assert kappa_estimate(pairs[:2] + off, CAM)[1] > 0  # type: ignore[index]
    # a near static thing judged with kappa 30 % off: many deviations of the box noise
    # alone, within a few of the box noise and the error together
    near0, near1 = project(1.0, 8.0, 0.5, 1.7), project(1.0, 5.0, 0.5, 1.7)
    k = 3.0 / (F * CAM_H)
    assert ground_significance(near0, near1, 1.3 * k, CAM, 1.0) > 3.0
    assert ground_significance(near0, near1, 1.3 * k, CAM, 1.0, kappa_se=0.3 * k) < 3.0


def test_a_thing_far_out_on_the_ground_is_not_judged_but_counts_for_kappa() -> None:
    # a building 40 m out: its box is tall, but its ground contact is 5 px below the
    # horizon, where a pixel is a fifth of its distance
    world = World({**STREET.things, "building": (-9.0, 40.0, 8.0, 10.0, 0.0, 0.0)})
    labels = {**LABELS, "building": "building"}
    b0, b1 = world.boxes(0.0, 6.0), world.boxes(1.0, 6.0)
    assert b1["building"][3] - HORIZON < 8 and b1["building"][3] - b1["building"][1] > 30
    state = _state(b0, labels)
    objs = objects(b1, labels, ids=True)
    got, _ = motions(objs, [None] * len(objs), state, 1_000_000_000, CAM, MotionRule(min_px=8))
    motion = {o.track_id: g.get("motion") for o, g in zip(objs, got, strict=True)}
    assert motion["building"] is None
    assert motion["tree"] == "static" and motion["crosser"] == "moving"


def test_a_signal_above_the_road_is_moving_only_beyond_its_scale_noise() -> None:
    # judged by its own scale: a pixel more of height, 60 px out from the focus of
    # expansion, moves the predicted point by 7 px
    sign0 = (150.0, 20.0, 156.0, 38.0)
    state = _state({"sign": sign0}, {"sign": "traffic light"})

    def judged(b1: tuple[float, float, float, float]) -> str | None:
        obj = objects({"sign": b1}, {"sign": "traffic light"}, ids=True)
        return motions(obj, [None], state, 500_000_000, CAM, RULE)[0][0].get("motion")

    assert judged((150.0, 19.0, 156.0, 39.0)) == "static"  # box noise (speed 0.68 > 0.4)
    assert judged((175.0, 20.0, 181.0, 38.0)) == "moving"  # 25 px sideways
