"""A perspective-correct street for the contextual drives: ego speed, world objects, boxes.

The street drives of :mod:`.world` place boxes by hand (a tree and a walking person move
alike in the image). The contextual drives need boxes a motion estimator can separate
into "moving" and "static" by ego-motion compensation, so here every object has a world
position, size and velocity and its box is the projection of its extent:

* a pinhole camera 1.4 m above a flat ground, image 192x128, horizon row
  ``Y_H = 0.4 * H`` (51.2), principal point column ``W / 2``, focal length ``F`` = 150 px;
* the ego car drives along +Z in the centre of its lane (X = 0, lanes 3.5 m wide,
  sidewalks at ``|X|`` of about 5.5-8.5 m) with a piecewise-linear speed profile that can
  stop and start again (:class:`Speed`);
* an object at lateral ``X``, distance ``Z`` (from the camera), width ``w``, height ``h``
  and elevation ``e`` (0 on the ground, a signal head on its pole, a cone on a truck
  bed) projects to ``x0, x1 = W/2 + F (X -/+ w/2) / Z``, ``y1 = Y_H + F (1.4 - e) / Z``,
  ``y0 = y1 - F h / Z``; clipped to the image and dropped nearer than 2 m, beyond the
  perception range (60 m), off the image or under 2 px (``render._clip``).

So for a static ground object two frames ``dt`` apart scale by ``s`` with
``(s - 1) / (y1 - Y_H) = v dt / (F * 1.4)`` (``v`` the ego speed), and a walking one does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from itertools import pairwise
from typing import Literal

from logscan_evalgen.kinds import Kind, Style
from logscan_evalgen.render import Box, _clip
from logscan_evalgen.world import Convention, H, W

F = 150.0
CAM_H = 1.4
Y_H = 0.4 * H
CX = W / 2
Z_MIN = 2.0
RANGE = 60.0
FPS = 10

#: (t, X, Z): a world position at a time; positions are linear between keyframes, held outside.
Key = tuple[float, float, float]
#: (track id or None for any track, label): what must be in view for the contextual condition.
Need = tuple[str | None, str]


@dataclass(frozen=True)
class Speed:
    """The ego car's speed profile: (t, v) knots, linear between them, held outside."""

    knots: tuple[tuple[float, float], ...]

    def v(self, t: float) -> float:
        ks = self.knots
        if t <= ks[0][0]:
            return ks[0][1]
        for (ta, va), (tb, vb) in pairwise(ks):
            if t <= tb:
                return va + (vb - va) * (t - ta) / max(1e-9, tb - ta)
        return ks[-1][1]

    def z(self, t: float) -> float:
        """Distance travelled from t = 0 (exact: the integral of a piecewise-linear speed)."""
        pts = [0.0, *(k for k, _ in self.knots if 0.0 < k < t), t]
        return sum((b - a) * (self.v(a) + self.v(b)) / 2.0 for a, b in pairwise(pts))


@dataclass(frozen=True)
class Actor:
    """One object of a contextual drive: what perception calls it (over time) and where it is.

    ``states``: (from t, kind) in time order -- a traffic light turning green, an officer
    changing gesture, are one track whose class changes, as real state-in-class models
    log them. ``path``: world keyframes; for a carried object (``carrier`` set) a single
    offset from its carrier, which it moves with."""

    track: str
    states: tuple[tuple[float, Kind], ...]
    width: float
    height: float
    path: tuple[Key, ...]
    elevation: float = 0.0
    t_in: float = -math.inf
    t_out: float = math.inf
    carrier: str | None = None
    anomaly: bool = False  # takes part in the drive's contextual anomaly

    @property
    def kind(self) -> Kind:
        return self.states[0][1]

    @property
    def kinds(self) -> tuple[Kind, ...]:
        return tuple(k for _t, k in self.states)

    def kind_at(self, t: float) -> Kind:
        out = self.states[0][1]
        for t0, k in self.states:
            if t >= t0:
                out = k
        return out

    def own_position(self, t: float) -> tuple[float, float]:
        p = self.path
        if t <= p[0][0]:
            return p[0][1], p[0][2]
        for (ta, xa, za), (tb, xb, zb) in pairwise(p):
            if t <= tb:
                f = (t - ta) / max(1e-9, tb - ta)
                return xa + f * (xb - xa), za + f * (zb - za)
        return p[-1][1], p[-1][2]


def still(track: str, kind: Kind, w: float, h: float, x: float, z: float, **kw) -> Actor:
    """A static object (world velocity 0)."""
    return Actor(track, ((0.0, kind),), w, h, ((0.0, x, z),), **kw)


def walker(
    track: str,
    kind: Kind,
    w: float,
    h: float,
    t0: float,
    x: float,
    z: float,
    vx: float,
    vz: float,
    t1: float,
    **kw,
) -> Actor:
    """An object at (x, z) at ``t0`` moving at (vx, vz) m/s until ``t1`` (held before and after)."""
    d = t1 - t0
    path = ((t0, x, z), (t1, x + vx * d, z + vz * d))
    return Actor(track, ((0.0, kind),), w, h, path, **kw)


@dataclass(frozen=True)
class Seen:
    """An actor in view at a frame: its class then, its box, distance and world velocity."""

    actor: Actor
    kind: Kind
    box: Box
    z: float  # distance from the camera, m
    velocity: tuple[float, float]  # world (vx, vz), m/s


@dataclass(frozen=True)
class CtxDrive:
    """A drive of the contextual family (a camera model, world objects, a condition).

    ``needs``: the contextual anomaly -- every (track, label) pair in view at once (a
    track of None: any object with that label), within ``need_window``; its span is the
    ground-truth interval. Empty for nominal drives and hard negatives. ``slot`` fixes the
    log's start time, so a log is the same bytes in both corpora."""

    name: str
    split: Literal["fit", "eval", "dev"]
    style: Style
    convention: Convention
    seed: int
    duration_s: float
    ego: Speed
    actors: tuple[Actor, ...]
    scenario: str
    track_ids: bool
    slot: int
    needs: tuple[Need, ...] = ()
    need_window: tuple[float, float] = (-math.inf, math.inf)
    #: road markings: ("zebra", z0, z1) crosswalks and ("stop", z, z) stop lines (world Z)
    marks: tuple[tuple[str, float, float], ...] = ()
    family: str = "contextual"
    _by_track: dict[str, Actor] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        tracks = [a.track for a in self.actors]
        if len(set(tracks)) != len(tracks):
            raise ValueError(f"{self.name}: duplicate track ids")
        self._by_track.update({a.track: a for a in self.actors})

    @property
    def objects(self) -> tuple[Actor, ...]:
        return self.actors

    @property
    def times(self) -> list[float]:
        return [k / FPS for k in range(int(self.duration_s * FPS))]

    def position(self, a: Actor, t: float) -> tuple[float, float]:
        """World (X, Z) of ``a`` at ``t`` (a carried object's is its carrier's plus offset)."""
        x, z = a.own_position(t)
        if a.carrier is not None:
            cx, cz = self.position(self._by_track[a.carrier], t)
            return cx + x, cz + z
        return x, z

    def velocity(self, a: Actor, t: float, dt: float = 0.01) -> tuple[float, float]:
        (xa, za), (xb, zb) = self.position(a, t - dt), self.position(a, t + dt)
        return (xb - xa) / (2 * dt), (zb - za) / (2 * dt)

    def exists(self, a: Actor, t: float) -> bool:
        if not a.t_in <= t <= a.t_out:
            return False
        return a.carrier is None or self.exists(self._by_track[a.carrier], t)

    def seen(self, t: float) -> list[Seen]:
        """Every actor in view at ``t`` with its box, far to near (carried after carrier)."""
        out: list[Seen] = []
        ego_z = self.ego.z(t)
        for a in self.actors:
            if not self.exists(a, t):
                continue
            x, zw = self.position(a, t)
            z = zw - ego_z
            if not Z_MIN <= z <= RANGE:
                continue
            y1 = Y_H + F * (CAM_H - a.elevation) / z
            raw = (
                CX + F * (x - a.width / 2) / z,
                y1 - F * a.height / z,
                CX + F * (x + a.width / 2) / z,
                y1,
            )
            if min(raw[2] - raw[0], raw[3] - raw[1]) < 2.0:
                continue
            box = _clip(raw)
            if box is None:
                continue
            out.append(Seen(a, a.kind_at(t), box, z, self.velocity(a, t)))
        out.sort(key=lambda s: (-s.z, s.actor.carrier is not None))
        return out

    def holds(self, t: float, seen: list[Seen]) -> bool:
        """Whether the contextual condition holds at ``t`` given what is in view."""
        if not self.needs or not self.need_window[0] <= t <= self.need_window[1]:
            return False
        return all(
            any(s.kind.label == label and (tr is None or s.actor.track == tr) for s in seen)
            for tr, label in self.needs
        )

    @cached_property
    def anomaly_spans(self) -> list[tuple[float, float]]:
        """(first, last) frame time of the condition; it is one contiguous span by design."""
        on = [t for t in self.times if self.holds(t, self.seen(t))]
        if not on:
            return []
        k0, k1 = round(on[0] * FPS), round(on[-1] * FPS)
        if len(on) != k1 - k0 + 1:
            raise ValueError(f"{self.name}: the contextual condition is not one span")
        return [(on[0], on[-1])]


__all__ = [
    "CAM_H",
    "CX",
    "RANGE",
    "Y_H",
    "Actor",
    "CtxDrive",
    "F",
    "Need",
    "Seen",
    "Speed",
    "still",
    "walker",
]
