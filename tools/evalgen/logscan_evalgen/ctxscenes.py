"""Building blocks of the contextual drives: a street, a signalled junction, cones, a truck.

Each builder adds world objects (:class:`~.camera.Actor`) to a :class:`Scene`, which hands
out track ids and draws every random choice from the drive's seed. World layout: the ego
lane is X in [-1.75, 1.75], the oncoming lane [-5.25, -1.75], a bike and parking strip on
the right up to the kerb at 5.5 m, sidewalks out to 8.5 m, buildings behind them.
"""

from __future__ import annotations

import random

from logscan_evalgen.camera import Actor, Speed, still, walker
from logscan_evalgen.ctxkinds import (
    BED,
    BUILDING,
    CAR_ONCOMING,
    CAR_PARKED,
    CONE_ON_TRUCK,
    FLATBED,
    GREEN_LIGHT,
    HYDRANT,
    LAMP,
    PED_CROSSWALK,
    PED_WAITING,
    PEDESTRIAN,
    RED_LIGHT,
    SIZE,
    TREE,
)
from logscan_evalgen.kinds import Kind

#: Where the ego camera sits behind the stop line when it waits there, m.
STOP_GAP = 3.0


def stop_go(v: float, t_brake: float, t_stop: float, t_go: float, t_cruise: float) -> Speed:
    """Cruise at ``v``, brake to a stop by ``t_stop``, wait until ``t_go``, speed up again."""
    return Speed(((0.0, v), (t_brake, v), (t_stop, 0.0), (t_go, 0.0), (t_cruise, v)))


class Scene:
    """Collects a drive's actors and road markings; track ids are handed out in order."""

    def __init__(self, seed: int, duration: float) -> None:
        self.rnd = random.Random(seed)
        self.duration = duration
        self.actors: list[Actor] = []
        self.marks: list[tuple[str, float, float]] = []
        self._next = 1

    def tid(self) -> str:
        self._next += 1
        return str(100 + self._next)

    def add(self, a: Actor) -> Actor:
        self.actors.append(a)
        return a

    def still(
        self, kind: Kind, x: float, z: float, size: tuple[float, float] | None = None, **kw
    ) -> Actor:
        w, h = size or SIZE[kind.label]
        return self.add(still(self.tid(), kind, w, h, x, z, **kw))

    def mover(
        self,
        kind: Kind,
        t0: float,
        x: float,
        z: float,
        vx: float,
        vz: float,
        t1: float,
        size: tuple[float, float] | None = None,
        **kw,
    ) -> Actor:
        w, h = size or SIZE[kind.label]
        return self.add(walker(self.tid(), kind, w, h, t0, x, z, vx, vz, t1, **kw))


def _free(z: float, keep_out: tuple[tuple[float, float], ...]) -> bool:
    return not any(a <= z <= b for a, b in keep_out)


def street(sc: Scene, z0: float, z1: float, keep_out: tuple[tuple[float, float], ...] = ()) -> None:
    """Ordinary static street objects along both sides from ``z0`` to ``z1`` (world Z)."""
    keep = keep_out
    rnd = sc.rnd
    for side in (-1.0, 1.0):
        z = z0 + rnd.uniform(0, 10)
        while z < z1:  # trees on the verge behind the sidewalk
            if _free(z, keep):
                w, h = rnd.uniform(2.4, 3.2), rnd.uniform(5.0, 7.0)
                sc.still(TREE, side * rnd.uniform(7.6, 8.2), z, (w, h))
            z += rnd.uniform(15, 24)
        z = z0 + rnd.uniform(5, 25)
        while z < z1:  # lamp posts at the kerb
            if _free(z, keep):
                sc.still(LAMP, side * 5.9, z)
            z += rnd.uniform(28, 36)
        z = z0 + rnd.uniform(0, 15)
        while z < z1:  # buildings behind the sidewalk
            w, h = rnd.uniform(7, 10), rnd.uniform(8, 12)
            sc.still(BUILDING, side * rnd.uniform(13.0, 14.5), z, (w, h))
            z += rnd.uniform(24, 34)
        z = z0 + rnd.uniform(10, 40)
        while z < z1:  # fire hydrants on the sidewalk
            if _free(z, keep):
                sc.still(HYDRANT, side * 6.2, z)
            z += rnd.uniform(40, 70)
    z = z0 + rnd.uniform(5, 20)
    while z < z1:  # parked cars on the right
        if _free(z, keep) and _free(z + 6, keep):
            for j in range(rnd.randint(1, 2)):
                sc.still(CAR_PARKED, 4.4, z + 5.5 * j)
        z += rnd.uniform(28, 45)


def walkers(sc: Scene, n: int, z0: float, z1: float) -> None:
    """``n`` people walking along the sidewalks (either direction, 1.2-1.5 m/s)."""
    rnd = sc.rnd
    for _ in range(n):
        side = rnd.choice((-1.0, 1.0))
        vz = rnd.choice((-1.0, 1.0)) * rnd.uniform(1.2, 1.5)
        sc.mover(
            PEDESTRIAN,
            0.0,
            side * rnd.uniform(6.6, 7.6),
            rnd.uniform(z0, z1),
            0.0,
            vz,
            sc.duration,
        )


def oncoming(sc: Scene, ego: Speed, times: list[float]) -> None:
    """Cars in the oncoming lane, each entering the perception range at one of ``times``."""
    for te in times:
        v = sc.rnd.uniform(7.0, 10.0)
        sc.mover(
            CAR_ONCOMING, te, -3.5, ego.z(te) + 58.0, 0.0, -v, te + 12.0, t_in=te, t_out=te + 12.0
        )


def junction(
    sc: Scene,
    z_stop: float,
    lights: tuple[tuple[float, Kind], ...],
    crossing: list[float],
    waiting: int,
) -> None:
    """A signalled junction past the stop line at ``z_stop``: two signals (one over the lane,
    one on a pole at the far right corner) showing ``lights``, a crosswalk before the
    junction that people cross at ``crossing`` start times, ``waiting`` people standing at
    the far kerb, a crosswalk on the far side."""
    rnd = sc.rnd
    w, h = SIZE[RED_LIGHT.label]
    zl = z_stop + 20.0
    sc.add(Actor(sc.tid(), lights, w, h, ((0.0, 1.2, zl),), elevation=4.6))
    sc.add(Actor(sc.tid(), lights, w, h, ((0.0, 6.6, zl),), elevation=2.3))
    sc.marks += [("stop", z_stop, z_stop), ("zebra", z_stop + 1.0, z_stop + 4.0)]
    sc.marks.append(("zebra", z_stop + 17.0, z_stop + 20.0))
    for j, t0 in enumerate(crossing):
        side = 1.0 if j % 2 == 0 else -1.0
        v = rnd.uniform(1.2, 1.5)
        t1 = t0 + 13.0 / v
        z = z_stop + 2.5 + rnd.uniform(-0.5, 0.5)
        sc.mover(PED_CROSSWALK, t0, side * 6.5, z, -side * v, 0.0, t1, t_in=t0, t_out=t1)
    for j in range(waiting):
        side = 1.0 if j % 2 == 0 else -1.0
        sc.still(PED_WAITING, side * rnd.uniform(6.4, 7.0), z_stop + 16.5 + rnd.uniform(-1, 1))


def officer(sc: Scene, z_stop: float, states: tuple[tuple[float, Kind], ...], **kw) -> Actor:
    """A police officer standing in the junction, left of the ego lane, gesturing ``states``."""
    w, h = SIZE["police officer signalling stop"]
    return sc.add(Actor(sc.tid(), states, w, h, ((0.0, -2.6, z_stop + 9.0),), **kw))


def cones(sc: Scene, kind: Kind, x: float, z0: float, n: int, step: float = 3.0) -> None:
    """A row of ``n`` traffic cones at ``x`` from ``z0`` (roadworks: static)."""
    for j in range(n):
        sc.still(kind, x + sc.rnd.uniform(-0.15, 0.15), z0 + step * j)


def flatbed(sc: Scene, keys: tuple[tuple[float, float, float], ...], n_cones: int, **kw) -> Actor:
    """A flatbed truck in the ego lane along ``keys`` with ``n_cones`` cones on its bed
    (their box inside the truck's: at its rear face, standing on the bed)."""
    w, h = SIZE["truck"]
    truck = sc.add(Actor(sc.tid(), ((0.0, FLATBED),), w, h, keys, **kw))
    cw, ch = SIZE["traffic cone"]
    for j in range(n_cones):
        dx = (j - (n_cones - 1) / 2) * 0.6
        sc.add(
            Actor(
                sc.tid(),
                ((0.0, CONE_ON_TRUCK),),
                cw,
                ch,
                ((0.0, dx, 0.0),),
                elevation=BED,
                carrier=truck.track,
            )
        )
    return truck


def follow(
    ego: Speed, gap: tuple[tuple[float, float], ...], t1: float
) -> tuple[tuple[float, float, float], ...]:
    """Keyframes (1 s apart) of a vehicle in the ego lane ``gap`` metres ahead of the ego
    camera (the gap linear between its (t, m) knots)."""
    g = Speed(gap)
    return tuple((float(t), 0.0, ego.z(float(t)) + g.v(float(t))) for t in range(int(t1) + 2))


def signal(*changes: tuple[float, str]) -> tuple[tuple[float, Kind], ...]:
    """A light's states from (t, "red" / "green") changes."""
    return tuple((t, RED_LIGHT if c == "red" else GREEN_LIGHT) for t, c in changes)


__all__ = [
    "STOP_GAP",
    "Scene",
    "cones",
    "flatbed",
    "follow",
    "junction",
    "officer",
    "oncoming",
    "signal",
    "stop_go",
    "street",
    "walkers",
]
