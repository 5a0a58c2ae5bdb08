"""What the corpus shows: object catalogues, phrasing styles, scenarios and the fixed split.

Nothing here comes from ``tools/samplegen``: the scenes, the object classes, the
anomaly kinds and the wording are this corpus's own. Three phrasing styles, one
per log, as fleets mix them:

* ``labels``: a class name only ("tree", "truck");
* ``short``: a class name and a short relation ("tree by the road");
* ``long``: a rich phrase ("tall street tree on the grass verge").

Every log is either in the ``fit`` split (nominal drives and clean episodes, the
only data a detector may be fitted or calibrated on) or the ``eval`` split
(what is reported). The split is fixed here and written into the corpus.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from logscan_evalgen.kinds import (
    ANOMALIES,
    CARRIED,
    FALLEN_LIGHT,
    FIT_KINDS,
    UNSEEN_BENIGN,
    Kind,
    Style,
)

if TYPE_CHECKING:
    from logscan_evalgen.camera import CtxDrive

Convention = Literal["vision_msgs", "json"]

W, H = 192, 128
HORIZON = 46
MW, MH = 192, 144


@dataclass(frozen=True)
class Placed:
    """One object of a drive: its class, when it is in view, which side, its track id."""

    kind: Kind
    t_in: float
    t_out: float
    side: float  # -1 left of the lane .. +1 right; 0 in the lane
    track: str
    carrier: str | None = None  # track id of the vehicle carrying it
    anomaly: bool = False


@dataclass(frozen=True)
class Drive:
    name: str
    split: Literal["fit", "eval", "dev"]
    style: Style
    convention: Convention
    seed: int
    duration_s: float
    objects: tuple[Placed, ...]
    scenario: str

    @property
    def anomaly_spans(self) -> list[tuple[float, float]]:
        return [(o.t_in, o.t_out) for o in self.objects if o.anomaly]


# --------------------------------------------------------------------------- the corpus


def _p(kind: Kind, t_in: float, t_out: float, side: float, track: str, **kw) -> Placed:
    return Placed(kind, t_in, t_out, side, track, **kw)


def _ordinary(kinds: dict[str, Kind], seed: int, duration: float, first_track: int) -> list[Placed]:
    """A street's worth of ordinary objects drawn from ``kinds`` (deterministic per seed)."""
    import random

    rnd = random.Random(seed)
    out: list[Placed] = []
    names = sorted(kinds)
    t = 0.0
    track = first_track
    while t < duration - 2.0:
        kind = kinds[rnd.choice(names)]
        life = rnd.uniform(3.0, 6.0) if kind.placement != "lane" else rnd.uniform(4.0, 9.0)
        side = 0.0 if kind.placement == "lane" else rnd.choice((-1.0, 1.0))
        if kind.placement == "lane" and kind.label in ("bus", "motorcycle"):
            side = 0.6
        out.append(_p(kind, t, min(duration, t + life), side, str(track)))
        track += 1
        t += rnd.uniform(0.6, 1.6)
    return out


def benign_mix(unseen: bool, dropped: tuple[str, ...], extra: dict[str, Kind]) -> dict[str, Kind]:
    """The fitting classes; with ``unseen``, without ``dropped`` and with ``extra`` instead."""
    mix = dict(FIT_KINDS)
    if unseen:
        mix = {k: v for k, v in mix.items() if k not in dropped}
        mix.update(extra)
    return mix


def _benign_mix(unseen: bool) -> dict[str, Kind]:
    return benign_mix(unseen, ("building", "bus"), UNSEEN_BENIGN)


def drives() -> list[Drive | CtxDrive]:
    """The street drives (4 fitting, 10 evaluated: 6 anomalous, 4 nominal), then the
    contextual family's (:mod:`.ctxdrives`: 3 fitting junctions, 6 anomalous, 3 hard
    negatives), whose boxes follow a camera model (:mod:`.camera`)."""
    from logscan_evalgen.ctxdrives import ctx_drives

    out: list[Drive] = []
    styles: tuple[Style, ...] = ("labels", "short", "long")
    conv: tuple[Convention, ...] = ("vision_msgs", "json")
    dur = 16.0
    for i, style in enumerate(("labels", "short", "long", "short")):
        seed = 100 + i
        objs = _ordinary(FIT_KINDS, seed, dur, 1)
        out.append(
            Drive(
                f"fit/drive/street_{i + 1:02d}",
                "fit",
                style,
                conv[i % 2],
                seed,
                dur,
                tuple(objs),
                "nominal",
            )
        )  # type: ignore[arg-type]
    for i in range(4):
        seed = 200 + i
        objs = _ordinary(_benign_mix(True), seed, dur, 1)
        out.append(
            Drive(
                f"eval/drive/nominal_{i + 1:02d}",
                "eval",
                styles[i % 3],
                conv[(i + 1) % 2],
                seed,
                dur,
                tuple(objs),
                "nominal",
            )
        )
    truck, van = FIT_KINDS["truck"], FIT_KINDS["van"]
    specials: list[tuple[str, list[Placed]]] = [
        (
            "carried_traffic_light",
            [
                _p(truck, 4.0, 11.0, 0.0, "900"),
                _p(CARRIED["traffic light"], 4.0, 11.0, 0.0, "901", carrier="900", anomaly=True),
            ],
        ),
        (
            "carried_speed_sign",
            [
                _p(van, 5.0, 12.0, 0.0, "900"),
                _p(CARRIED["speed limit sign"], 5.0, 12.0, 0.0, "901", carrier="900", anomaly=True),
            ],
        ),
        ("fallen_traffic_light", [_p(FALLEN_LIGHT, 6.0, 11.0, 0.0, "900", anomaly=True)]),
        ("mattress_on_road", [_p(ANOMALIES["mattress"], 5.0, 10.0, 0.0, "900", anomaly=True)]),
        ("cow_on_road", [_p(ANOMALIES["cow"], 7.0, 12.0, 0.0, "900", anomaly=True)]),
        ("sofa_on_road", [_p(ANOMALIES["sofa"], 4.0, 9.0, 0.0, "900", anomaly=True)]),
    ]
    for i, (scen, special) in enumerate(specials):
        seed = 300 + i
        base = [
            o
            for o in _ordinary(_benign_mix(i % 2 == 0), seed, dur, 1)
            if o.kind.placement != "lane"
        ]
        out.append(
            Drive(
                f"eval/drive/{scen}",
                "eval",
                styles[i % 3],
                conv[i % 2],
                seed,
                dur,
                tuple(base + special),
                scen,
            )
        )
    return [*out, *ctx_drives()]


__all__ = [
    "ANOMALIES",
    "CARRIED",
    "FIT_KINDS",
    "UNSEEN_BENIGN",
    "Drive",
    "Kind",
    "Placed",
    "drives",
]
