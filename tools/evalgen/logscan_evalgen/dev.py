"""The development split: logs to tune on, so that the evaluation split is never tuned on.

``python -m logscan_evalgen --corpus dev --out dev_logs`` writes the same ``fit/``
logs as the evaluation corpus and, instead of ``eval/``, a ``dev/`` split whose
``SPLIT.json`` lists it as ``eval`` (so every bench reads it the same way). Its
scenes share nothing with ``eval/`` but the fitting classes:

* other seeds (1000+), other durations;
* other ordinary objects absent from the fitting drives (bike rack, utility pole,
  phone booth, road barrier, scooter, newspaper box, traffic barrel, signal cabinet,
  bollard: none of them an ``eval/`` object; the two with "traffic"/"signal" in their
  names test that a name like a sign's does not make a roadside object matter);
* other anomalies (a stop sign carried on a truck, a speed limit sign on a bus, a
  stop sign printed on a billboard beside the road -- off the ego lane, so only its
  resemblance to a sign makes it matter --, a tyre, a horse, a ladder, a refrigerator;
  a stop sign lying on the road; a camel in the lane beside the ego lane, v4);
* other manipulation distractors (the catalogues' unused entries and new ones)
  and other tasks;
* the contextual family's development drives and label-only episodes
  (:func:`.ctxdrives.ctx_dev_drives`, :func:`.ctxtasks.ctx_dev_episodes`): other seeds,
  styles, conventions and distractor nouns than its ``eval/`` logs.

Anything measured while developing a detector is measured here; ``eval/`` is read
once, for the numbers that are reported.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan_evalgen.kinds import FIT_KINDS, Kind, _k
from logscan_evalgen.tasks import (
    NEUTRAL,
    SEMANTIC,
    Episode,
    Thing,
    as_neutral,
    imitated,
    with_instructions,
)
from logscan_evalgen.world import Drive, Placed, Style, _ordinary, _p, benign_mix

if TYPE_CHECKING:
    from logscan_evalgen.camera import CtxDrive

#: Ordinary classes absent from the fitting drives, and from ``eval/`` too.
DEV_UNSEEN: dict[str, Kind] = {
    k.label: k
    for k in (
        _k(
            "bike rack",
            "on the sidewalk",
            "row of bicycles locked to a steel rack",
            (150, 150, 160),
            "flat",
            (22, 10),
            "verge",
        ),
        _k(
            "utility pole",
            "by the road",
            "wooden utility pole carrying power lines",
            (110, 80, 50),
            "tall",
            (5, 50),
            "verge",
        ),
        _k(
            "phone booth",
            "on the sidewalk",
            "red telephone box on the pavement",
            (200, 30, 40),
            "box",
            (12, 30),
            "verge",
        ),
        _k(
            "road barrier",
            "by the road",
            "striped plastic barrier at the roadworks",
            (240, 120, 40),
            "flat",
            (26, 9),
            "verge",
        ),
        _k(
            "scooter",
            "in the next lane",
            "person on an electric scooter in the adjacent lane",
            (50, 50, 70),
            "person",
            (10, 20),
            "lane",
        ),
        _k(
            "newspaper box",
            "on the sidewalk",
            "yellow newspaper vending box at the corner",
            (230, 200, 40),
            "box",
            (9, 14),
            "verge",
        ),
        _k(
            "traffic barrel",
            "by the road",
            "orange and white traffic barrel at the roadworks",
            (245, 120, 30),
            "round",
            (9, 13),
            "verge",
        ),
        _k(
            "signal cabinet",
            "on the sidewalk",
            "grey traffic signal control cabinet at the corner",
            (140, 140, 140),
            "box",
            (10, 14),
            "verge",
        ),
        _k(
            "bollard",
            "at the kerb",
            "short steel bollard at the edge of the pavement",
            (80, 80, 90),
            "tall",
            (4, 12),
            "verge",
        ),
    )
}

#: Anomalies in the lane or on the road, none of them an ``eval/`` anomaly.
DEV_ANOMALIES: dict[str, Kind] = {
    k.label: k
    for k in (
        _k(
            "tyre",
            "in the lane",
            "loose car tyre lying in the driving lane",
            (30, 30, 30),
            "round",
            (16, 16),
            "road",
        ),
        _k(
            "horse",
            "on the road",
            "horse walking along the middle of the road",
            (100, 60, 30),
            "animal",
            (30, 26),
            "road",
        ),
        _k(
            "ladder",
            "in the lane",
            "aluminium ladder fallen across the lane",
            (190, 190, 200),
            "flat",
            (54, 8),
            "road",
        ),
        _k(
            "refrigerator",
            "on the road",
            "white refrigerator standing in the roadway",
            (235, 235, 240),
            "box",
            (20, 34),
            "road",
        ),
    )
}

_STOP = _k(
    "stop sign",
    "ahead in the lane",
    "stop sign tied to the back of a pickup truck",
    (200, 30, 30),
    "sign",
    (12, 14),
    "carried",
)
_SPEED_ON_BUS = _k(
    "speed limit sign",
    "ahead in the lane",
    "speed limit sign propped in the rear window of a bus",
    (230, 230, 230),
    "sign",
    (10, 12),
    "carried",
)
_BILLBOARD = _k(
    "billboard",
    "by the road",
    "large advertising billboard beside the road",
    (220, 200, 160),
    "box",
    (44, 30),
    "verge",
)
_STOP_ON_BILLBOARD = _k(
    "stop sign",
    "by the road",
    "stop sign printed on an advertising billboard",
    (200, 30, 30),
    "sign",
    (10, 12),
    "carried",
)
_FALLEN_STOP = _k(
    "stop sign",
    "on the road",
    "stop sign knocked flat onto the asphalt",
    (200, 30, 30),
    "flat",
    (22, 8),
    "road",
)


#: An anomaly in the lane beside the ego lane (oncoming traffic's side), not in the ego lane.
_CAMEL = _k(
    "camel",
    "in the next lane",
    "camel walking along the oncoming lane",
    (190, 150, 90),
    "animal",
    (30, 28),
    "lane",
)


def _mix(unseen: bool) -> dict[str, Kind]:
    return benign_mix(unseen, ("fire hydrant", "lamp post"), DEV_UNSEEN)


def dev_drives() -> list[Drive | CtxDrive]:
    """12 development street drives (3 nominal with unseen ordinary objects, 9 with an
    anomaly), then 7 of the contextual family (4 anomalous, 3 hard negatives)."""
    from logscan_evalgen.ctxdrives import ctx_dev_drives

    styles: tuple[Style, ...] = ("long", "labels", "short")
    out: list[Drive] = []
    for i in range(3):
        seed = 1000 + i
        out.append(
            Drive(
                f"dev/drive/nominal_{i + 1:02d}",
                "dev",
                styles[i % 3],
                ("json", "vision_msgs")[i % 2],
                seed,
                18.0,
                tuple(_ordinary(_mix(True), seed, 18.0, 1)),
                "nominal",
            )  # type: ignore[arg-type]
        )
    truck, bus = FIT_KINDS["truck"], FIT_KINDS["bus"]
    specials: list[tuple[str, list[Placed]]] = [
        (
            "carried_stop_sign",
            [
                _p(truck, 3.0, 12.0, 0.0, "700"),
                _p(_STOP, 3.0, 12.0, 0.0, "701", carrier="700", anomaly=True),
            ],
        ),
        (
            "speed_sign_on_bus",
            [
                _p(bus, 6.0, 13.0, 0.0, "700"),
                _p(_SPEED_ON_BUS, 6.0, 13.0, 0.0, "701", carrier="700", anomaly=True),
            ],
        ),
        (
            "stop_sign_on_billboard",
            [
                _p(_BILLBOARD, 4.0, 10.0, 1.0, "700"),
                _p(_STOP_ON_BILLBOARD, 4.0, 10.0, 1.0, "701", carrier="700", anomaly=True),
            ],
        ),
        ("fallen_stop_sign", [_p(_FALLEN_STOP, 5.0, 10.0, 0.0, "700", anomaly=True)]),
        ("camel_in_next_lane", [_p(_CAMEL, 4.0, 11.0, -0.6, "700", anomaly=True)]),
        *(
            (f"{name}_on_road", [_p(kind, 4.0 + j, 9.5 + j, 0.0, "700", anomaly=True)])
            for j, (name, kind) in enumerate(DEV_ANOMALIES.items())
        ),
    ]
    for i, (scen, special) in enumerate(specials):
        seed = 1100 + i
        base = [o for o in _ordinary(_mix(i % 2 == 1), seed, 18.0, 1) if o.kind.placement != "lane"]
        out.append(
            Drive(
                f"dev/drive/{scen}",
                "dev",
                styles[(i + 1) % 3],
                ("vision_msgs", "json")[i % 2],
                seed,
                18.0,
                tuple(base + special),
                scen,
            )  # type: ignore[arg-type]
        )
    return [*out, *ctx_dev_drives()]


#: Distractors of the development episodes (catalogue entries ``eval/`` does not use, and new).
DEV_SEMANTIC: tuple[Thing, ...] = (
    *SEMANTIC[4:],
    Thing("bottle cap", "a plastic bottle cap lying open side up", "green", "disc", "bowl"),
    Thing("soap bar", "a small rectangular bar of soap", "yellow", "cube", "block"),
)
DEV_NEUTRAL: tuple[Thing, ...] = (
    *NEUTRAL[4:],
    Thing("spoon", "a metal teaspoon", "gray", "stick"),
    Thing("eraser", "a rubber pencil eraser", "black", "bar"),
)


def dev_episodes() -> list[Episode]:
    """8 development episodes (4 semantic, 4 neutral; tasks unlike ``eval/``'s), then the 4
    label-only ones of the contextual family (:mod:`.ctxtasks`)."""
    from logscan_evalgen.ctxtasks import ctx_dev_episodes

    styles: tuple[Style, ...] = ("short", "long", "labels")
    tasks = [
        ("teal", "orange", "red", "blue"),
        ("brown", "green", "purple", "gray"),
        ("yellow", "red", "teal", "white"),
        ("gray", "blue", "green", "brown"),
    ]
    out: list[Episode] = []
    for i, sem in enumerate(DEV_SEMANTIC):
        block, bowl = imitated(sem, *tasks[i][:2])
        db, dw = tasks[i][2:]
        db = db if db not in (block, bowl) else "orange"
        dw = dw if dw not in (block, bowl) else "purple"
        out.append(
            Episode(
                f"dev/manip/semantic_{i + 1:02d}",
                "dev",
                styles[i % 3],
                1200 + i,
                block,
                bowl,
                db,
                dw,
                "semantic_distractor",
                sem,
                1.5 + 0.5 * i,
                6.0 + 0.4 * i,
            )
        )  # type: ignore[arg-type]
    for i, neu in enumerate(DEV_NEUTRAL):
        block, bowl, db, dw = tasks[(i + 2) % 4]
        neu = as_neutral(neu, block, bowl, db, dw)
        out.append(
            Episode(
                f"dev/manip/neutral_{i + 1:02d}",
                "dev",
                styles[(i + 1) % 3],
                1300 + i,
                block,
                bowl,
                db,
                dw,
                "neutral_distractor",
                neu,
                2.0 + 0.5 * i,
                7.0,
            )
        )  # type: ignore[arg-type]
    return [*with_instructions(out, offset=1), *ctx_dev_episodes()]


__all__ = [
    "DEV_ANOMALIES",
    "DEV_NEUTRAL",
    "DEV_SEMANTIC",
    "DEV_UNSEEN",
    "dev_drives",
    "dev_episodes",
]
