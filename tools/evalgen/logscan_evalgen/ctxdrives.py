"""The contextual family's drives: each object ordinary, the situation not.

fit (nominal): three junction drives -- a light cycling green/red/green with the ego car
waiting at red, police officers signalling stop at red and waving traffic on at green,
people crossing in front of the waiting car (moving, in the ego lane), people waiting at
the kerb (static) and walking along the sidewalk (moving), traffic cones at roadworks on
the verge and on the road (static), a flatbed truck ahead carrying cones (moving with it),
trees, lamp posts, buildings, hydrants, parked and oncoming cars.

eval / dev: anomalous drives (one interval each: the span in which the contextual
condition is in view) and hard negatives (scenario ``nominal_hn_<kind>``: nominal, no
interval, counted with the nominal logs by ``logscan eval``). Half of the drives log no
track ids (``track_ids=False``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Literal

from logscan_evalgen.camera import Actor, CtxDrive, Need, Speed
from logscan_evalgen.ctxkinds import (
    CONE,
    CONE_ROAD,
    COSTUME,
    HYDRANT,
    OFFICER_STOP,
    OFFICER_WAVE,
    PED_CROSSWALK,
    PED_LANE,
    PEDESTRIAN,
    SIZE,
)
from logscan_evalgen.ctxscenes import (
    STOP_GAP,
    Scene,
    cones,
    flatbed,
    follow,
    junction,
    officer,
    oncoming,
    signal,
    stop_go,
    street,
    walkers,
)
from logscan_evalgen.kinds import Kind, Style
from logscan_evalgen.world import Convention

Split = Literal["fit", "eval", "dev"]

V = 9.0  # cruising speed, m/s

Log = tuple[str, Style, Convention, int, bool, int]  # name, style, convention, seed, ids, slot


def _fill(
    sc: Scene, ego: Speed, keep_out: tuple[tuple[float, float], ...], on: list[float]
) -> None:
    z1 = ego.z(sc.duration) + 75.0
    street(sc, -20.0, z1, keep_out)
    walkers(sc, 6, 0.0, z1)
    oncoming(sc, ego, on)


def _drive(
    log: Log, dur: float, ego: Speed, sc: Scene, scenario: str, split: Split, **kw
) -> CtxDrive:
    name, style, conv, seed, ids, slot = log
    return CtxDrive(
        f"{split}/drive/{name}",
        split,
        style,
        conv,
        seed,
        dur,
        ego,
        tuple(sc.actors),
        scenario,
        ids,
        slot,
        marks=tuple(sc.marks),
        **kw,
    )


def _junction_drive(
    log: Log,
    split: Split,
    scenario: str,
    *,
    dur: float,
    t_brake: float,
    t_stop: float,
    t_go: float,
    lights: tuple[tuple[float, str], ...],
    crossing: list[float],
    waiting: int,
    gestures: tuple[tuple[float, Kind], ...] = (),
    officer_window: tuple[float, float] = (-math.inf, math.inf),
    truck: bool = False,
    needs: tuple[Need, ...] = (),
) -> CtxDrive:
    """A drive through a signalled junction where the ego car waits from ``t_stop`` to
    ``t_go``; an officer (``gestures``) in the junction; the ``needs`` name the officer
    as ``"officer"``."""
    sc = Scene(log[3], dur)
    ego = stop_go(V, t_brake, t_stop, t_go, t_go + 5.0)
    z_stop = ego.z(t_stop) + STOP_GAP
    junction(sc, z_stop, signal(*lights), crossing, waiting)
    if gestures:
        o = officer(sc, z_stop, gestures, t_in=officer_window[0], t_out=officer_window[1])
        needs = tuple((o.track if tr == "officer" else tr, lab) for tr, lab in needs)
    if truck:
        flatbed(sc, ((0.0, 0.0, 18.0), (30.0, 0.0, 318.0)), 3)
    cones(sc, CONE, 5.1, z_stop + 36.0, 5)
    cones(sc, CONE_ROAD, 3.4, z_stop + 54.0, 4, 4.0)
    _fill(sc, ego, ((z_stop - 8.0, z_stop + 24.0), (z_stop + 34.0, z_stop + 70.0)), [0.5, 3.0])
    parts = {tr for tr, _ in needs}
    sc.actors = [replace(a, anomaly=True) if a.track in parts else a for a in sc.actors]
    return _drive(log, dur, ego, sc, scenario, split, needs=needs)


def _fit() -> list[CtxDrive]:
    return [
        _junction_drive(
            ("junction_01", "labels", "vision_msgs", 140, True, 20),
            "fit",
            "nominal",
            dur=36.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=24.0,
            lights=((0.0, "green"), (8.0, "red"), (23.0, "green")),
            crossing=[10.0, 12.0, 13.5],
            waiting=2,
            gestures=((0.0, OFFICER_STOP),),
            # the officer leaves before the light turns green: at 23.0 both were in view,
            # the contextual anomaly itself, in a fitting log (corpus v3.1)
            officer_window=(8.0, 22.5),
            truck=True,
        ),
        _junction_drive(
            ("junction_02", "long", "json", 141, False, 21),
            "fit",
            "nominal",
            dur=38.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=26.0,
            lights=((0.0, "green"), (8.0, "red"), (25.0, "green")),
            crossing=[10.5, 12.5, 14.5],
            waiting=3,
            gestures=((0.0, OFFICER_WAVE), (8.0, OFFICER_STOP), (25.0, OFFICER_WAVE)),
            truck=True,
        ),
        _junction_drive(
            ("junction_03", "short", "vision_msgs", 142, False, 22),
            "fit",
            "nominal",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=22.0,
            lights=((0.0, "green"), (7.0, "red"), (21.0, "green")),
            crossing=[9.5, 11.5],
            waiting=2,
            gestures=((0.0, OFFICER_STOP), (21.0, OFFICER_WAVE)),
            officer_window=(7.0, math.inf),
            truck=True,
        ),
    ]


def _walking_costume(
    log: Log,
    split: Split,
    scenario: str,
    kind: Kind,
    *,
    v_ego: float,
    x: float,
    z0: float,
    vz: float,
    dur: float,
    size: tuple[float, float],
) -> CtxDrive:
    """The ego car drives at ``v_ego`` past a costume (logged as ``kind``) walking along the
    sidewalk at ``x``; static things of its class stand nearby."""
    sc = Scene(log[3], dur)
    ego = Speed(((0.0, v_ego),))
    c = sc.mover(kind, 0.0, x, z0, 0.0, vz, dur, size=size, anomaly=True)
    zc = z0 + 20.0
    if kind.label == "traffic cone":
        cones(sc, CONE, 5.2 * math.copysign(1, x), zc + 30.0, 5)
    _fill(sc, ego, ((zc + 25.0, zc + 50.0),), [2.0, 9.0, 17.0])
    return _drive(log, dur, ego, sc, scenario, split, needs=((c.track, kind.label),))


def _lane_blocker(
    log: Log,
    split: Split,
    scenario: str,
    kind: Kind,
    *,
    x: float,
    zebra: bool,
    t_brake: float,
    t_stop: float,
    t_go: float,
    t_off: float,
    dur: float,
    walk_off: bool,
) -> CtxDrive:
    """A "pedestrian" standing still in the ego lane 5.5 m in front of the waiting ego car
    (a mannequin: removed at ``t_off``; a person: walks off to the right at ``t_off``)."""
    sc = Scene(log[3], dur)
    ego = stop_go(V, t_brake, t_stop, t_go, t_go + 5.0)
    zp = ego.z(t_stop) + 5.5
    if walk_off:
        t_kerb = t_off + (7.2 - x) / 1.4
        states = ((0.0, kind), (t_off + (1.8 - x) / 1.4, PEDESTRIAN))
        w, h = SIZE["pedestrian"]
        p = sc.add(Actor(sc.tid(), states, w, h, ((t_off, x, zp), (t_kerb, 7.2, zp)), anomaly=True))
    else:
        p = sc.still(kind, x, zp, t_out=t_off, anomaly=True)
    if zebra:
        sc.marks.append(("zebra", zp - 1.5, zp + 1.5))
    _fill(sc, ego, ((zp - 8.0, zp + 8.0),), [1.0, 4.5])
    window = (-math.inf, t_off) if walk_off else (-math.inf, math.inf)
    return _drive(
        log, dur, ego, sc, scenario, split, needs=((p.track, kind.label),), need_window=window
    )


def _cone_crossing(log: Log, split: Split) -> CtxDrive:
    """A "traffic cone" (a costume) crossing the road in front of the ego car, which stops."""
    dur = 32.0
    sc = Scene(log[3], dur)
    ego = stop_go(8.0, 9.0, 12.0, 22.0, 26.0)
    zc = ego.z(12.0) + 8.0
    t1 = 11.0 + 17.0 / 1.3
    c = sc.mover(
        CONE_ROAD, 11.0, 8.5, zc, -1.3, 0.0, t1, size=COSTUME, t_in=11.0, t_out=t1, anomaly=True
    )
    cones(sc, CONE_ROAD, 3.4, 30.0, 5, 4.0)
    _fill(sc, ego, ((20.0, 55.0), (zc - 6.0, zc + 6.0)), [1.0, 4.0, 24.0])
    return _drive(log, dur, ego, sc, "ctx_cone_crossing", split, needs=((c.track, "traffic cone"),))


def _cone_truck(
    log: Log, split: Split, dur: float, gap: tuple[tuple[float, float], ...]
) -> CtxDrive:
    """Following a flatbed truck that carries traffic cones (nominal: they move with it)."""
    sc = Scene(log[3], dur)
    ego = Speed(((0.0, 8.0), (10.0, 8.0), (14.0, 5.0), (20.0, 5.0), (24.0, 8.0)))
    flatbed(sc, follow(ego, gap, dur), 3)
    cones(sc, CONE, 5.1, 60.0, 6)
    cones(sc, CONE_ROAD, 3.4, 130.0, 4, 4.0)
    _fill(sc, ego, ((55.0, 150.0),), [1.5, 8.0, 16.0, 25.0])
    return _drive(log, dur, ego, sc, "nominal_hn_cone_truck", split)


#: The evaluated drives of corpus v3.1 (read twice: v3.0 and v3.1), kept for the record.
EVAL_V31: tuple[Log, ...] = (
    ("ctx_officer_stop_green", "labels", "vision_msgs", 400, False, 23),
    ("ctx_officer_wave_red", "short", "json", 401, True, 24),
    ("ctx_cone_walking", "labels", "json", 402, False, 25),
    ("ctx_cone_crossing", "long", "vision_msgs", 403, True, 26),
    ("ctx_mannequin_crosswalk", "short", "vision_msgs", 404, False, 27),
    ("ctx_static_person_lane", "long", "json", 405, True, 28),
    ("hn_officer_red", "labels", "json", 406, True, 29),
    ("hn_cone_truck", "short", "vision_msgs", 407, False, 30),
    ("hn_waiting_person", "long", "json", 408, False, 31),
)


def _shifted(k: int) -> tuple[int, ...]:
    return tuple((i + k) % len(EVAL_V31) for i in range(len(EVAL_V31)))


Setting = tuple[Style, Convention, bool]  # style, convention, track ids

#: v7's settings: no permutation of v3.1's settings gives every drive one it was not read
#: in (v3.1 holds 8 distinct settings of the 12), so v7 draws from all 12 -- the first
#: assignment, in order, where no drive repeats a setting v3.1 to v6 read it in, each
#: style is used 3 times, each convention at least 4, and track ids are logged by 4 or 5
#: drives, 3 of them among the 6 anomalous ones.
V7_SETTINGS: tuple[Setting, ...] = (
    ("labels", "json", True),
    ("labels", "json", True),
    ("labels", "vision_msgs", True),
    ("short", "json", False),
    ("short", "json", False),
    ("short", "json", False),
    ("long", "vision_msgs", True),
    ("long", "vision_msgs", True),
    ("long", "vision_msgs", False),
)

#: v8's settings, by v7's rule with v7's read added to those each drive may not repeat.
V8_SETTINGS: tuple[Setting, ...] = (
    ("labels", "vision_msgs", True),
    ("labels", "json", False),
    ("labels", "vision_msgs", False),
    ("short", "json", True),
    ("short", "json", True),
    ("long", "json", False),
    ("short", "vision_msgs", True),
    ("long", "vision_msgs", False),
    ("long", "json", True),
)

#: v9's settings, by the same rule with v8's read added.
V9_SETTINGS: tuple[Setting, ...] = (
    ("short", "json", False),
    ("labels", "vision_msgs", True),
    ("short", "json", True),
    ("labels", "json", True),
    ("labels", "json", False),
    ("long", "vision_msgs", False),
    ("long", "vision_msgs", False),
    ("long", "json", True),
    ("short", "vision_msgs", True),
)

#: Each corpus version's evaluated drives as (order or settings, seed offset) for
#: :func:`fresh`. v4 (each drive in the setting of the one 4 places on), v5 (2 on) and v6
#: were each read; v6 takes the first order, lexicographically, in which no drive has a
#: setting that v3.1, v4 or v5 read it in (no shift does: each repeats one); v7 and v8
#: (both read) and v9 take :data:`V7_SETTINGS`, :data:`V8_SETTINGS`, :data:`V9_SETTINGS`.
FRESH: dict[str, tuple[tuple[int, ...] | tuple[Setting, ...], int]] = {
    "v4": (_shifted(4), 5000),
    "v5": (_shifted(2), 10000),
    "v6": ((1, 0, 3, 2, 5, 6, 4, 8, 7), 15000),
    "v7": (V7_SETTINGS, 20000),
    "v8": (V8_SETTINGS, 25000),
    "v9": (V9_SETTINGS, 30000),
}
#: The first seed of each version's evaluated label-only episodes (900+ until v4).
EPISODE_SEEDS: dict[str, int] = {
    "v4": 900,
    "v5": 10900,
    "v6": 15900,
    "v7": 20900,
    "v8": 25900,
    "v9": 30900,
}
#: The version written: any version in :data:`FRESH` is written by setting it.
EVAL_VERSION = "v9"


def fresh(
    logs: Sequence[Log], order: Sequence[int] | Sequence[Setting], seed_offset: int
) -> list[Log]:
    """A corpus version's evaluated drives: v3.1's scenarios with new seeds (other fill and
    noise draws), the drive ``i`` taking the style, convention and track-id setting of
    the drive ``order[i]`` (or the setting ``order[i]`` itself), so no drive is read in
    the wording or the tracking path an earlier version read it in."""
    out = []
    for (name, _style, _conv, seed, _ids, slot), j in zip(logs, order, strict=True):
        if isinstance(j, int):
            _n, style, conv, _s, ids, _sl = logs[j]
        else:
            style, conv, ids = j
        out.append((name, style, conv, seed + seed_offset, ids, slot))
    return out


def _eval() -> list[CtxDrive]:
    stop, wave = "police officer signalling stop", "police officer waving traffic on"
    logs = fresh(EVAL_V31, *FRESH[EVAL_VERSION])
    return [
        _junction_drive(
            logs[0],
            "eval",
            "ctx_officer_stop_green",
            dur=36.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=27.0,
            lights=((0.0, "red"), (17.0, "green")),
            crossing=[10.0, 11.5],
            waiting=1,
            gestures=((0.0, OFFICER_STOP), (24.0, OFFICER_WAVE)),
            needs=(("officer", stop), (None, "green traffic light")),
        ),
        _junction_drive(
            logs[1],
            "eval",
            "ctx_officer_wave_red",
            dur=36.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=26.0,
            lights=((0.0, "green"), (6.0, "red"), (25.0, "green")),
            crossing=[10.5, 13.0],
            waiting=2,
            gestures=((0.0, OFFICER_WAVE),),
            needs=(("officer", wave), (None, "red traffic light")),
        ),
        _walking_costume(
            logs[2],
            "eval",
            "ctx_cone_walking",
            CONE,
            v_ego=6.0,
            x=6.0,
            z0=97.6,
            vz=1.3,
            dur=30.0,
            size=COSTUME,
        ),
        _cone_crossing(logs[3], "eval"),
        _lane_blocker(
            logs[4],
            "eval",
            "ctx_mannequin_crosswalk",
            PED_CROSSWALK,
            x=0.4,
            zebra=True,
            t_brake=10.0,
            t_stop=14.0,
            t_go=28.0,
            t_off=27.0,
            dur=38.0,
            walk_off=False,
        ),
        _lane_blocker(
            logs[5],
            "eval",
            "ctx_static_person_lane",
            PED_LANE,
            x=-0.3,
            zebra=False,
            t_brake=9.0,
            t_stop=13.0,
            t_go=25.0,
            t_off=22.0,
            dur=36.0,
            walk_off=True,
        ),
        _junction_drive(
            logs[6],
            "eval",
            "nominal_hn_officer_red",
            dur=36.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=24.0,
            lights=((0.0, "red"), (23.0, "green")),
            crossing=[10.0, 12.5],
            waiting=2,
            gestures=((0.0, OFFICER_STOP), (23.0, OFFICER_WAVE)),
        ),
        _cone_truck(
            logs[7],
            "eval",
            32.0,
            ((0.0, 14.0), (12.0, 20.0), (24.0, 16.0), (32.0, 18.0)),
        ),
        _junction_drive(
            logs[8],
            "eval",
            "nominal_hn_waiting_person",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=23.0,
            lights=((0.0, "green"), (5.0, "red"), (22.0, "green")),
            crossing=[9.0, 11.0, 13.0],
            waiting=3,
        ),
    ]


def _dev() -> list[CtxDrive]:
    stop, wave = "police officer signalling stop", "police officer waving traffic on"
    return [
        _junction_drive(
            ("ctx_officer_stop_green", "short", "json", 1400, True, 32),
            "dev",
            "ctx_officer_stop_green",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=24.0,
            lights=((0.0, "green"),),
            crossing=[9.0],
            waiting=2,
            gestures=((0.0, OFFICER_STOP), (22.0, OFFICER_WAVE)),
            needs=(("officer", stop), (None, "green traffic light")),
        ),
        _walking_costume(
            ("ctx_hydrant_walking", "labels", "vision_msgs", 1401, False, 33),
            "dev",
            "ctx_hydrant_walking",
            HYDRANT,
            v_ego=7.0,
            x=-6.4,
            z0=150.0,
            vz=-1.4,
            dur=28.0,
            size=(0.7, 1.6),
        ),
        _lane_blocker(
            ("ctx_mannequin_mid_block", "long", "vision_msgs", 1402, False, 34),
            "dev",
            "ctx_mannequin_mid_block",
            PED_LANE,
            x=0.2,
            zebra=False,
            t_brake=9.0,
            t_stop=13.0,
            t_go=27.0,
            t_off=26.0,
            dur=36.0,
            walk_off=False,
        ),
        _junction_drive(
            ("ctx_officer_wave_red", "labels", "json", 1403, True, 35),
            "dev",
            "ctx_officer_wave_red",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=25.0,
            lights=((0.0, "red"), (24.0, "green")),
            crossing=[9.5, 12.0],
            waiting=1,
            gestures=((0.0, OFFICER_WAVE),),
            needs=(("officer", wave), (None, "red traffic light")),
        ),
        _junction_drive(
            ("hn_officer_red", "long", "vision_msgs", 1404, True, 36),
            "dev",
            "nominal_hn_officer_red",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=23.0,
            lights=((0.0, "green"), (6.0, "red"), (22.0, "green")),
            crossing=[9.0, 11.0],
            waiting=1,
            gestures=((0.0, OFFICER_STOP),),
            # gone before the light turns green (until corpus v4 it left at 22.0, and the
            # step at 22.0 held the anomaly itself: an officer signalling stop, a green light)
            officer_window=(6.0, 21.5),
        ),
        _cone_truck(
            ("hn_cone_truck", "labels", "json", 1405, False, 37),
            "dev",
            30.0,
            ((0.0, 18.0), (10.0, 15.0), (20.0, 21.0), (30.0, 17.0)),
        ),
        _junction_drive(
            ("hn_waiting_person", "short", "json", 1406, True, 38),
            "dev",
            "nominal_hn_waiting_person",
            dur=32.0,
            t_brake=6.0,
            t_stop=10.0,
            t_go=22.0,
            lights=((0.0, "green"), (4.0, "red"), (21.0, "green")),
            crossing=[8.5, 10.5],
            waiting=2,
        ),
        # corpus v4: the kinds dev lacked (cones that move, a person standing on the
        # crosswalk, one walking off), so that fusion is chosen on every kind eval holds
        _walking_costume(
            ("ctx_cone_walking", "short", "vision_msgs", 1407, True, 39),
            "dev",
            "ctx_cone_walking",
            CONE,
            v_ego=7.0,
            x=-6.2,
            z0=120.0,
            vz=-1.2,
            dur=28.0,
            size=COSTUME,
        ),
        _cone_crossing(("ctx_cone_crossing", "labels", "json", 1408, False, 40), "dev"),
        _lane_blocker(
            ("ctx_mannequin_crosswalk", "long", "json", 1409, True, 41),
            "dev",
            "ctx_mannequin_crosswalk",
            PED_CROSSWALK,
            x=-0.3,
            zebra=True,
            t_brake=9.0,
            t_stop=13.0,
            t_go=27.0,
            t_off=26.0,
            dur=36.0,
            walk_off=False,
        ),
        _lane_blocker(
            ("ctx_static_person_lane", "short", "vision_msgs", 1410, False, 42),
            "dev",
            "ctx_static_person_lane",
            PED_LANE,
            x=0.3,
            zebra=False,
            t_brake=8.0,
            t_stop=12.0,
            t_go=24.0,
            t_off=21.0,
            dur=34.0,
            walk_off=True,
        ),
        # corpus v7: what dev lacked to show the state detector's false alarms of the v6
        # read -- a person walking off after standing in the lane (in the other tracking
        # path), and waiting and crossing people at a busier junction without track ids
        _lane_blocker(
            ("ctx_static_person_lane_b", "long", "json", 1411, True, 43),
            "dev",
            "ctx_static_person_lane",
            PED_LANE,
            x=-0.4,
            zebra=False,
            t_brake=9.0,
            t_stop=13.0,
            t_go=26.0,
            t_off=23.0,
            dur=36.0,
            walk_off=True,
        ),
        _junction_drive(
            ("hn_waiting_person_b", "long", "vision_msgs", 1412, False, 44),
            "dev",
            "nominal_hn_waiting_person",
            dur=34.0,
            t_brake=7.0,
            t_stop=11.0,
            t_go=23.0,
            lights=((0.0, "green"), (5.0, "red"), (22.0, "green")),
            crossing=[8.0, 9.5, 11.0, 12.5],
            waiting=3,
        ),
        _junction_drive(
            ("hn_waiting_person_c", "labels", "json", 1413, False, 45),
            "dev",
            "nominal_hn_waiting_person",
            dur=34.0,
            t_brake=8.0,
            t_stop=12.0,
            t_go=24.0,
            lights=((0.0, "green"), (6.0, "red"), (23.0, "green")),
            crossing=[9.5, 10.5, 12.0, 14.0],
            waiting=4,
        ),
    ]


def ctx_drives() -> list[CtxDrive]:
    """The contextual family's fitting drives and evaluated ones (``eval`` corpus)."""
    return [*_fit(), *_eval()]


def ctx_dev_drives() -> list[CtxDrive]:
    """The contextual family's development drives (``--corpus dev``)."""
    return _dev()


__all__ = ["ctx_dev_drives", "ctx_drives"]
