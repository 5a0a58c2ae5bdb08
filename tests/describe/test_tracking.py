"""Tracks without logged ids, and motion with the ego motion taken out (``describe.tracking``)."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from logscan.describe.base import DescribeContext
from logscan.describe.relations import RelationsDescriber, RelationsOptions
from logscan.describe.tracking import (
    Camera,
    MotionRule,
    TrackState,
    advance,
    associate,
    estimate_kappa,
    ground_speed,
    motions,
    with_tracks,
)
from logscan.records import Frame, LogInfo, SceneDescription, SceneObject

W, H, HORIZON, F, CAM_H = 192, 128, 0.4 * 128, 150.0, 1.4
CAM = Camera(W, H, HORIZON, F)
RULE = MotionRule(min_px=4)


def _state(
    boxes: dict[str, tuple[float, float, float, float]], labels: dict[str, str]
) -> TrackState:
    """A camera's state after one frame at t = 0 holding ``boxes``."""
    return TrackState(
        0, boxes={k: (labels[k], b) for k, b in boxes.items()}, history=[(0, dict(boxes))]
    )


def project(x: float, z: float, width: float, height: float) -> tuple[float, float, float, float]:
    """The image box of an upright object standing on the ground at lateral ``x``, depth ``z``."""
    bottom = HORIZON + F * CAM_H / z
    cx = W / 2 + F * x / z
    w, h = F * width / z, F * height / z
    return (cx - w / 2, bottom - h, cx + w / 2, bottom)


class World:
    """Objects on a ground plane seen by a forward camera at ``ego_z`` (metres)."""

    def __init__(self, things: dict[str, tuple[float, float, float, float, float, float]]):
        # id -> (x, z, width, height, vx, vz)
        self.things = things

    def boxes(self, t: float, ego_speed: float) -> dict[str, tuple[float, float, float, float]]:
        ego = ego_speed * t
        out = {}
        for tid, (x, z, w, h, vx, vz) in self.things.items():
            if z + vz * t - ego > 2.0:
                out[tid] = project(x + vx * t, z + vz * t - ego, w, h)
        return out


def _objs(boxes: dict[str, tuple[float, ...]], labels: dict[str, str], ids: bool) -> tuple:
    return tuple(
        SceneObject(labels[k], "", b, 0.9, {}, k if ids else None)  # type: ignore[arg-type]
        for k, b in boxes.items()
    )


STREET = World(
    {
        "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
        "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
        "hydrant": (4.0, 18.0, 0.4, 0.7, 0.0, 0.0),
        "bin": (-4.5, 20.0, 0.6, 1.0, 0.0, 0.0),
        "walker": (4.5, 16.0, 0.5, 1.7, 0.0, -1.4),  # along the kerb, towards the car
        "crosser": (2.0, 20.0, 0.5, 1.7, -1.4, 0.0),  # across the road
    }
)
LABELS = {
    "tree": "tree",
    "lamp": "lamp post",
    "hydrant": "fire hydrant",
    "bin": "trash can",
    "walker": "pedestrian",
    "crosser": "pedestrian",
}


@pytest.mark.parametrize("ego_speed", [0.0, 6.0])
def test_static_objects_are_static_and_walkers_move_whatever_the_ego_speed(
    ego_speed: float,
) -> None:
    b0, b1 = STREET.boxes(0.0, ego_speed), STREET.boxes(1.0, ego_speed)
    state = _state(b0, LABELS)
    objs = _objs(b1, LABELS, ids=True)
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
    objs = _objs(b1, {"tree": "x", "lamp": "x", "car": "x"}, ids=True)
    got, _ = motions(objs, [None] * 3, state, 1_000_000_000, CAM, RULE)
    assert [g["motion"] for g in got] == ["static", "static", "moving"]


def test_a_carried_object_counts_its_seconds_as_the_other_motions_do() -> None:
    # a cone riding on a lead car at the ego speed: carried for as long as the car moves
    world = World(
        {
            "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
            "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
            "car": (0.0, 12.0, 1.8, 1.5, 0.0, 8.0),
            "cone": (0.0, 12.0, 0.4, 0.7, 0.0, 8.0),
        }
    )
    labels = {k: k for k in world.things}
    state, held = None, []
    for k in range(5):
        t_ns = k * 500_000_000
        objs = _objs(world.boxes(k * 0.5, 8.0), labels, ids=True)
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
    out = stage.relate(frames, descs, _context())
    hydrant = [next(o for o in d.objects if o.track_id == "hydrant") for d in out]
    assert [o.attributes.get("static_s") for o in hydrant[1:5]] == ["0.5", "1.0", "1.0", "1.0"]
    # a window task describes motion_gap_s + hold_s before its window
    assert stage.history_ns == round((stage.options.motion_gap_s + 1.0) * 1e9)


def test_kappa_needs_two_ground_objects_and_speed_is_zero_for_a_static_one() -> None:
    b0, b1 = project(6, 12, 0.5, 1), project(6, 9, 0.5, 1)
    assert estimate_kappa([(b0, b1)], CAM) is None
    kappa = estimate_kappa([(b0, b1), (project(-6, 20, 1, 3), project(-6, 17, 1, 3))], CAM)
    assert kappa is not None and ground_speed(b0, b1, kappa, 0.5, CAM) < 0.05


def test_unjudged_objects_get_no_motion_rather_than_a_guess() -> None:
    b0, b1 = STREET.boxes(0.0, 6.0), STREET.boxes(0.5, 6.0)
    state = _state({k: b for k, b in b0.items() if k != "tree"}, LABELS)
    objs = _objs(b1, LABELS, ids=True)
    got, _ = motions(objs, [None] * len(objs), state, 500_000_000, CAM, RULE)
    assert got[0] == {}  # the tree has no previous box
    # too small to judge
    got, _ = motions(objs, [None] * len(objs), state, 500_000_000, CAM, MotionRule(min_px=500))
    assert all(g == {} for g in got)
    # no previous frame at all, or no camera model (a table top)
    assert motions(objs, [None] * 6, None, 1, CAM, RULE)[0] == [{}] * 6
    assert motions(objs, [None] * 6, state, 500_000_000, None, RULE)[0] == [{}] * 6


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


def _context() -> DescribeContext:
    return DescribeContext(LogInfo("log.mcap", "mcap-ros2", 0, 10**10, ()))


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
        descs.append(SceneDescription(_objs(visible, LABELS, ids), "annotations"))
    return frames, descs


def test_the_tracker_gives_the_motion_the_logged_ids_give() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.options = RelationsOptions(motion_min_px=4)
    stage.source = None  # type: ignore[assignment]
    with_ids = stage.relate(*_sequence(ids=True), _context())
    without = stage.relate(*_sequence(ids=False), _context())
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
    out = stage.relate(frames, descs, _context())
    hydrant = [next(o for o in d.objects if o.track_id == "hydrant") for d in out]
    assert [o.attributes.get("static_s") for o in hydrant[1:4]] == ["0.5", "1.0", "1.5"]
    assert all("moving_s" not in o.attributes for o in hydrant)
    # a moving track counts its seconds of motion alike
    crosser = [o for d in out for o in d.objects if o.track_id == "crosser"]
    held = [o.attributes.get("moving_s") for o in crosser if o.attributes.get("motion") == "moving"]
    assert held[:3] == ["0.5", "1.0", "1.5"], held
    # a frame more than motion_gap_s after the last one is not compared with it
    late = [replace(frames[-1], t_ns=frames[-1].t_ns + 10**10)]
    again = stage.relate(late, [descs[-1]], _context())
    assert all("motion" not in o.attributes for o in again[0].objects)


def test_motion_words_put_the_motion_into_the_phrase_only_when_asked() -> None:
    stage = RelationsDescriber.__new__(RelationsDescriber)
    stage.source = None  # type: ignore[assignment]
    frames, descs = _sequence(ids=True, ego_speed=0.0)
    stage.options = RelationsOptions(motion_min_px=4)
    quiet = stage.relate(frames[:3], descs[:3], _context())
    stage.options = RelationsOptions(motion_min_px=4, motion_words=True)
    worded = stage.relate(frames[:3], descs[:3], _context())
    hydrant = next(o for o in worded[2].objects if o.track_id == "hydrant")
    crosser = next(o for o in worded[2].objects if o.track_id == "crosser")
    assert hydrant.phrase.endswith("standing still for 1.0 s") and crosser.phrase.endswith("moving")
    assert hydrant.attributes["relations"].endswith("standing still for 1.0 s")
    assert all("moving" not in o.phrase and "still" not in o.phrase for o in quiet[2].objects)


def test_on_a_logged_drive_the_tracker_agrees_with_the_logged_ids(tmp_path) -> None:  # type: ignore[no-untyped-def]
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
