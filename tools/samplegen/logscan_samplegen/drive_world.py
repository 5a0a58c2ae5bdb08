"""A straight-road driving world: placed objects, the ego's speed, a pinhole camera.

The world is one straight two-lane road (ego lane centred at x = 0, the
adjacent lane at x = -3.5 m) with sidewalks, roadside scenery and the
scenario's key objects. The ego follows a simple rule-based planner: cruise,
stop at stop signs, stop at red lights, and brake for the anomalies (as the
paper's stack did). Which objects are visible, and where, is decided here so
that drawing, perception and ground truth agree by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from logscan_samplegen.scenarios import LogSpec

W, H = 320, 240
FOCAL = 210.0
HORIZON = 100.0
CAM_HEIGHT = 1.4
NEAR_M = 3.0
#: Perception range: objects further than this are not reported (nor ground-truthed).
RANGE_M = 80.0
MIN_BOX_W, MIN_BOX_H = 3.0, 6.0

LANE_W = 3.5
ADJ_X = -LANE_W
ROAD_LEFT, ROAD_RIGHT = -1.5 * LANE_W, 0.5 * LANE_W
WALK_W = 2.5

CRUISE = 11.0
A_BRAKE = 2.6
A_ACC = 1.8

#: Light phases (seconds): green, yellow, red.
LIGHT_PHASES = (7.0, 2.0, 7.0)


@dataclass(slots=True)
class Thing:
    """One placed object. ``s0`` is its distance along the road at t=0, moving at ``speed``.

    ``label``/``predicate`` are what an exact perception stack reports (empty
    label: not reported, e.g. a pole). ``anomaly`` is the ground-truth kind or
    ``None``. ``parts`` are sub-objects drawn and reported with their own box.
    """

    kind: str
    x: float
    s0: float
    w: float
    h: float
    elev: float = 0.0
    speed: float = 0.0
    label: str = ""
    predicate: str = ""
    anomaly: str | None = None
    color: tuple[int, int, int] = (200, 200, 200)
    variant: str = ""
    phase: float = 0.0
    parts: list[Thing] = field(default_factory=list)

    def s_at(self, t: float) -> float:
        return self.s0 + self.speed * t

    def light_state(self, t: float) -> str:
        """Traffic-light colour at time ``t`` (a truck's light is stuck on red)."""
        if self.variant == "stuck_red":
            return "red"
        g, y, r = LIGHT_PHASES
        u = (t + self.phase) % (g + y + r)
        return "green" if u < g else ("yellow" if u < g + y else "red")


@dataclass(frozen=True, slots=True)
class Seen:
    """An object as the camera sees it at one instant: its (clipped) pixel box."""

    thing: Thing
    depth: float
    box: tuple[float, float, float, float]  # unclipped x0, y0, x1, y1
    clipped: tuple[float, float, float, float] | None  # None: not perceivable

    @property
    def visible(self) -> bool:
        return self.clipped is not None


def project(x: float, y: float, z: float) -> tuple[float, float]:
    """World (lateral, height, depth) to pixel (u, v)."""
    return W / 2 + FOCAL * x / z, HORIZON + FOCAL * (CAM_HEIGHT - y) / z


def thing_box(t: Thing, depth: float) -> tuple[float, float, float, float]:
    u0, v1 = project(t.x - t.w / 2, t.elev, depth)
    u1, v0 = project(t.x + t.w / 2, t.elev + t.h, depth)
    return u0, v0, u1, v1


def clip_box(box: tuple[float, float, float, float]) -> tuple[float, float, float, float] | None:
    """Clip to the frame; ``None`` when the rest is too small to perceive."""
    x0, y0 = max(box[0], 0.0), max(box[1], 0.0)
    x1, y1 = min(box[2], float(W)), min(box[3], float(H))
    if x1 - x0 < MIN_BOX_W or y1 - y0 < MIN_BOX_H:
        return None
    return round(x0, 1), round(y0, 1), round(x1, 1), round(y1, 1)


class DriveWorld:
    """Objects of one drive log and the ego trajectory through them."""

    def __init__(self, spec: LogSpec) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        self.things: list[Thing] = []
        self.stops: list[
            tuple[float, Thing | None, float]
        ] = []  # (s of stop line, light or None, hold s)
        self.stop_lines: list[float] = []
        self.intersections: list[float] = []
        self._build()
        self.times, self.ego_s, self.ego_v = self._simulate()

    # ---------------------------------------------------------------- building
    def _add(self, thing: Thing) -> Thing:
        self.things.append(thing)
        return thing

    def _stop_sign(self, s: float) -> None:
        self._add(Thing("pole", 2.6, s, 0.08, 2.1, color=(150, 150, 150)))
        self._add(
            Thing(
                "stop_sign",
                2.6,
                s,
                0.9,
                0.9,
                elev=1.9,
                label="stop sign",
                predicate="at the intersection",
            )
        )
        self.stops.append((s - 4.0, None, 2.0))
        self.stop_lines.append(s - 4.0)
        self.intersections.append(s)

    def _traffic_light(self, s: float) -> None:
        phase = float(self.rng.uniform(0, sum(LIGHT_PHASES)))
        self._add(Thing("light_pole", 2.7, s, 0.2, 5.4, color=(90, 90, 95), variant="arm"))
        light = self._add(
            Thing(
                "traffic_light",
                -0.2,
                s,
                0.5,
                1.3,
                elev=4.6,
                label="traffic light",
                predicate="above the road",
                phase=phase,
            )
        )
        self.stops.append((s - 5.0, light, 0.0))
        self.stop_lines.append(s - 5.0)
        self.intersections.append(s)

    def _scenery(self, length: float) -> None:
        rng = self.rng
        s = float(rng.uniform(5, 20))
        palette = [
            (190, 120, 90),
            (170, 170, 160),
            (210, 190, 150),
            (120, 130, 150),
            (200, 160, 120),
            (150, 100, 90),
        ]
        while s < length:
            side = 1.0 if rng.random() < 0.5 else -1.0
            if rng.random() < 0.5:
                w = float(rng.uniform(9, 16))
                self._add(
                    Thing(
                        "building",
                        side * (ROAD_RIGHT + WALK_W + 3 + w / 2)
                        if side > 0
                        else side * (-ROAD_LEFT + WALK_W + 3 + w / 2),
                        s,
                        w,
                        float(rng.uniform(6, 14)),
                        label="building",
                        predicate="by the road",
                        color=palette[int(rng.integers(len(palette)))],
                    )
                )
            else:
                x = ROAD_RIGHT + WALK_W + 1.2 if side > 0 else ROAD_LEFT - WALK_W - 1.2
                self._add(
                    Thing(
                        "tree",
                        x,
                        s,
                        float(rng.uniform(2.5, 3.5)),
                        float(rng.uniform(4.5, 6.5)),
                        label="tree",
                        predicate="near the road",
                        color=(40 + int(rng.integers(30)), 120 + int(rng.integers(40)), 40),
                    )
                )
            s += float(rng.uniform(12, 26))
        for _ in range(int(rng.integers(2, 4))):
            side = 1.0 if rng.random() < 0.6 else -1.0
            x = ROAD_RIGHT + 1.2 if side > 0 else ROAD_LEFT - 1.2
            shirt = [(200, 50, 50), (50, 90, 200), (230, 200, 60), (80, 160, 80)][
                int(rng.integers(4))
            ]
            self._add(
                Thing(
                    "pedestrian",
                    x,
                    float(rng.uniform(30, length)),
                    0.6,
                    1.75,
                    speed=float(rng.uniform(-1.2, 1.2)),
                    label="pedestrian",
                    predicate="on the sidewalk",
                    color=shirt,
                )
            )

    def _traffic(self, length: float, n_cars: int) -> None:
        rng = self.rng
        colors = [
            (200, 30, 30),
            (30, 60, 160),
            (230, 230, 230),
            (40, 40, 40),
            (180, 180, 190),
            (30, 120, 60),
        ]
        # kind, nearest start (m), width, height, speed range (m/s)
        vehicles = (("truck", 20, 2.5, 3.4, (5, 9)), ("car", 15, 1.9, 1.5, (4, 10)))
        for _ in range(n_cars):
            kind, near, w, h, (vmin, vmax) = vehicles[0] if rng.random() < 0.25 else vehicles[1]
            self._add(
                Thing(
                    kind,
                    ADJ_X,
                    float(rng.uniform(near, length)),
                    w,
                    h,
                    speed=float(rng.uniform(vmin, vmax)),
                    label=kind,
                    predicate="on the road",
                    color=colors[int(rng.integers(len(colors)))],
                )
            )
        # parked car on the right kerb now and then
        if rng.random() < 0.7:
            self._add(
                Thing(
                    "car",
                    ROAD_RIGHT + 1.1,
                    float(rng.uniform(40, length)),
                    1.9,
                    1.5,
                    label="car",
                    predicate="parked by the road",
                    color=colors[int(rng.integers(len(colors)))],
                )
            )

    def _billboard(self, s: float, stop_graphic: bool, x: float = 7.0) -> Thing:
        ads = ["SALE", "CAFE", "PIZZA", "BANK", "HOTEL"]
        board = self._add(
            Thing(
                "billboard",
                x,
                s,
                6.0,
                3.0,
                elev=3.0,
                label="billboard",
                predicate="by the road",
                color=[(40, 90, 170), (200, 70, 40), (60, 140, 80)][int(self.rng.integers(3))],
                variant="STOP & SHOP" if stop_graphic else ads[int(self.rng.integers(len(ads)))],
            )
        )
        if stop_graphic:
            board.parts.append(
                Thing(
                    "stop_sign",
                    x - 1.6,
                    s,
                    1.9,
                    1.9,
                    elev=3.55,
                    label="stop sign",
                    predicate="on a billboard",
                    anomaly="stop_sign_billboard",
                    variant="graphic",
                )
            )
        return board

    def _build(self) -> None:
        spec = self.spec
        rng = self.rng
        length = CRUISE * spec.duration_s + RANGE_M + 40
        sc = spec.scenario
        if sc == "nominal_stop_sign":
            self._stop_sign(float(rng.uniform(55, 75)))
            if spec.duration_s >= 24 or rng.random() < 0.5:
                self._stop_sign(float(rng.uniform(170, 190)))
        elif sc == "nominal_traffic_light":
            self._traffic_light(float(rng.uniform(60, 80)))
            self._traffic_light(float(rng.uniform(175, 200)))
        elif sc == "anomalous_stop_sign":
            s = float(rng.uniform(125, 135))
            if spec.variant == "poster":
                stand = self._add(
                    Thing(
                        "poster",
                        ROAD_RIGHT + 1.4,
                        s,
                        1.5,
                        2.1,
                        elev=0.3,
                        label="poster",
                        predicate="on the sidewalk",
                        color=(250, 245, 230),
                        variant="poster",
                    )
                )
                stand.parts.append(
                    Thing(
                        "stop_sign",
                        stand.x,
                        s,
                        1.0,
                        1.0,
                        elev=0.95,
                        label="stop sign",
                        predicate="on a poster",
                        anomaly="stop_sign_poster",
                        variant="graphic",
                    )
                )
                self.stops.append((s - 7.0, None, 1.5))  # the stack brakes for the picture
            else:
                self._billboard(s, stop_graphic=True)
                self.stops.append((s - 9.0, None, 1.5))
            self._billboard(float(rng.uniform(30, 45)), stop_graphic=False, x=-10.0)
            if rng.random() < 0.5:
                self._traffic_light(float(rng.uniform(230, 250)))
        elif sc == "anomalous_traffic_light":
            truck = self._add(
                Thing(
                    "flatbed",
                    ADJ_X,
                    float(rng.uniform(92, 102)),
                    2.5,
                    2.9,
                    speed=6.0,
                    label="truck",
                    predicate="on the road",
                    color=[(220, 220, 225), (40, 70, 140), (170, 30, 30)][int(rng.integers(3))],
                )
            )
            truck.parts.append(
                Thing(
                    "traffic_light",
                    ADJ_X + 0.45,
                    truck.s0,
                    0.55,
                    1.4,
                    elev=1.3,
                    speed=truck.speed,
                    label="traffic light",
                    predicate="on a truck",
                    anomaly="traffic_light_truck",
                    variant="stuck_red",
                )
            )
            if rng.random() < 0.6:
                self._stop_sign(float(rng.uniform(40, 55)))
        elif sc == "strange_object":
            kind = spec.variant or "elephant"
            size = {
                "airplane": (9.0, 4.0, 0.0),
                "boat": (6.0, 3.2, 0.0),
                "elephant": (4.0, 3.2, 0.0),
                "robot": (1.4, 2.4, 0.0),
                "train": (14.0, 4.0, 0.0),
            }[kind]
            speed = {"elephant": 0.6, "robot": 0.4, "train": 1.0}.get(kind, 0.0)
            self._add(
                Thing(
                    kind,
                    ADJ_X - (1.5 if kind in ("airplane", "train") else 0.0),
                    float(rng.uniform(120, 130)),
                    size[0],
                    size[1],
                    speed=speed,
                    label=kind,
                    predicate="on the road",
                    anomaly="strange_object",
                    variant=kind,
                )
            )
            if rng.random() < 0.5:
                self._stop_sign(float(rng.uniform(22, 30)))
        # a normal billboard or ad poster sometimes, in every class, so neither alone is the anomaly
        if rng.random() < 0.5 and not (sc == "anomalous_stop_sign" and spec.variant == "poster"):
            self._add(
                Thing(
                    "poster",
                    ROAD_RIGHT + 1.4,
                    float(rng.uniform(60, 200)),
                    1.5,
                    2.1,
                    elev=0.3,
                    label="poster",
                    predicate="on the sidewalk",
                    color=(250, 245, 230),
                    variant="ad",
                )
            )
        if rng.random() < 0.6 and sc != "anomalous_stop_sign":
            self._billboard(
                float(rng.uniform(90, 160)),
                stop_graphic=False,
                x=-10.5 if rng.random() < 0.5 else 8.0,
            )
        self._scenery(length)
        self._traffic(length, int(rng.integers(5, 9)))
        self.stops.sort(key=lambda st: st[0])

    # ---------------------------------------------------------------- ego
    def _simulate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate the ego planner at 100 Hz; returns (t, s, v) samples."""
        dt = 0.01
        n = round(self.spec.duration_s / dt) + 2
        ts = np.arange(n) * dt
        s_arr = np.zeros(n)
        v_arr = np.zeros(n)
        s, v = 0.0, CRUISE * 0.8
        served = [False] * len(self.stops)
        hold_until: float | None = None
        for i, t in enumerate(ts):
            target = CRUISE
            for k, (line, light, hold) in enumerate(self.stops):
                if served[k] or line < s - 0.5:
                    served[k] = served[k] or line < s - 0.5
                    continue
                d = line - s
                if light is not None:
                    state = light.light_state(float(t))
                    must = state == "red" or (state == "yellow" and d > v * v / (2 * A_BRAKE) + 2)
                    if not must:
                        continue
                if d < 0.6 and v < 0.2:
                    if light is None:
                        hold_until = t + hold if hold_until is None else hold_until
                        if t >= hold_until:
                            served[k] = True
                            hold_until = None
                            continue
                    target = 0.0
                else:
                    target = min(target, math.sqrt(max(0.0, 2 * A_BRAKE * max(0.0, d - 0.5))))
                break
            v = min(target, v + A_ACC * dt) if v < target else max(target, v - 2 * A_BRAKE * dt)
            s += v * dt
            s_arr[i], v_arr[i] = s, v
        return ts, s_arr, v_arr

    def ego_at(self, t: float) -> tuple[float, float]:
        """Ego (distance along road, speed) at time ``t`` seconds."""
        return float(np.interp(t, self.times, self.ego_s)), float(
            np.interp(t, self.times, self.ego_v)
        )

    def seen(self, t: float) -> list[Seen]:
        """Every object in front of the camera, far to near (drawing order)."""
        s_ego, _ = self.ego_at(t)
        out: list[Seen] = []
        for th in self.things:
            depth = th.s_at(t) - s_ego
            if depth < 1.5:
                continue
            out.append(self._seen(th, depth))
            for p in th.parts:
                out.append(self._seen(p, p.s_at(t) - s_ego))
        out.sort(key=lambda x: -x.depth)
        return out

    def _seen(self, th: Thing, depth: float) -> Seen:
        box = thing_box(th, depth)
        clipped = clip_box(box) if (th.label and NEAR_M <= depth <= RANGE_M) else None
        return Seen(th, depth, box, clipped)


__all__ = ["RANGE_M", "DriveWorld", "H", "Seen", "Thing", "W", "clip_box", "project", "thing_box"]
