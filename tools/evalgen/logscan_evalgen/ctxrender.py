"""Frames of the contextual drives: the road in perspective, then the objects far to near.

The shapes are :func:`.render._shape`'s; traffic lights draw their lit lamp, police
officers their gesture, traffic cones (and what is dressed as one) a cone. Road markings
(lane dashes, stop lines, crosswalks) sit at world positions, so they stand still when
the ego car waits and stream by when it drives.
"""

from __future__ import annotations

import cv2
import numpy as np

from logscan_evalgen.camera import CAM_H, CX, RANGE, Y_H, CtxDrive, F, Seen
from logscan_evalgen.render import _shape
from logscan_evalgen.world import H, W

ROAD = (-5.5, 5.5)  # kerbs, m
WALK = 8.5  # outer edge of the sidewalks, m
_NEAR = 1.0  # nearest ground distance drawn, m


def _pt(x: float, z: float) -> tuple[int, int]:
    z = max(_NEAR, z)
    return round(CX + F * x / z), round(Y_H + F * CAM_H / z)


def _quad(
    img: np.ndarray, xa: float, xb: float, za: float, zb: float, c: tuple[int, int, int]
) -> None:
    """A ground rectangle X in [xa, xb], distance Z in [za, zb] (clipped to what is drawn)."""
    za, zb = max(_NEAR, za), min(RANGE + 40.0, zb)
    if zb <= za:
        return
    pts = np.array([_pt(xa, za), _pt(xb, za), _pt(xb, zb), _pt(xa, zb)], np.int32)
    cv2.fillPoly(img, [pts], c)


def _ground(img: np.ndarray, d: CtxDrive, ego_z: float) -> None:
    far = RANGE + 40.0
    hy = int(np.ceil(Y_H))
    img[:hy] = (150, 190, 230)
    img[hy:] = (95, 140, 80)
    _quad(img, -WALK, WALK, 0.0, far, (170, 170, 165))  # sidewalks
    _quad(img, ROAD[0], ROAD[1], 0.0, far, (90, 90, 95))
    for x in (ROAD[0], ROAD[1]):  # kerbs
        _quad(img, x - 0.15, x + 0.15, 0.0, far, (210, 210, 205))
    _quad(img, 1.7, 1.8, 0.0, far, (235, 235, 235))  # bike strip edge
    k0 = int((ego_z - 6.0) // 6.0)
    for k in range(k0, k0 + int(far // 6.0) + 2):  # centre line dashes, 3 m every 6 m
        z = 6.0 * k - ego_z
        _quad(img, -1.85, -1.65, z, z + 3.0, (235, 235, 235))
    for what, z0, z1 in d.marks:
        za, zb = z0 - ego_z, z1 - ego_z
        if what == "stop":
            _quad(img, -1.75, 1.75, za, za + 0.4, (240, 240, 240))
        else:
            for j in range(11):
                x = ROAD[0] + 0.3 + j * 1.0
                _quad(img, x, x + 0.5, za, zb, (235, 235, 235))


def _signal(img: np.ndarray, s: Seen) -> None:
    x0, y0, x1, y1 = (round(v) for v in s.box)
    xm = (x0 + x1) // 2
    ground = round(Y_H + F * CAM_H / s.z)
    cv2.line(img, (xm, y1), (xm, min(H - 1, ground)), (110, 110, 110), 1)  # the pole
    cv2.rectangle(img, (x0, y0), (x1, y1), s.kind.colour, -1)
    r = max(1, (x1 - x0) // 3)
    red = s.kind.label.startswith("red")
    lamps = ((230, 40, 40) if red else (70, 30, 30), (70, 60, 20), (70, 30, 30))
    lamps = (lamps[0], lamps[1], (40, 60, 40) if red else (40, 230, 90))
    for k, lc in enumerate(lamps):
        cy = y0 + (k * 2 + 1) * (y1 - y0) // 6
        cv2.circle(img, (xm, cy), r, lc, -1)


def _cone(
    img: np.ndarray, b: tuple[float, float, float, float], colour: tuple[int, int, int]
) -> None:
    x0, y0, x1, y1 = (round(v) for v in b)
    xm = (x0 + x1) // 2
    cv2.fillPoly(img, [np.array([[x0, y1], [x1, y1], [xm, y0]], np.int32)], colour)
    ym = (y0 + 2 * y1) // 3
    half = max(1, (x1 - x0) // 5)
    cv2.line(img, (xm - half, ym), (xm + half, ym), (245, 245, 245), max(1, (y1 - y0) // 8))


def _officer(img: np.ndarray, s: Seen) -> None:
    _shape(img, "person", s.box, s.kind.colour)
    x0, y0, x1, _y1 = (round(v) for v in s.box)
    shoulder = y0 + (x1 - x0) + 1
    if "stop" in s.kind.label:  # arm up, palm out
        cv2.line(img, (x1, shoulder), (x1, y0), (230, 190, 160), 1)
    else:  # arm out to the side
        cv2.line(img, (x0, shoulder), (max(0, x0 - (x1 - x0)), shoulder + 1), (230, 190, 160), 1)


def _truck(img: np.ndarray, s: Seen) -> None:
    """A flatbed seen from behind: the cab above the bed, the bed with its wheels."""
    x0, y0, x1, y1 = (round(v) for v in s.box)
    bed = round(s.box[3] - F * 1.2 / s.z)
    inset = (x1 - x0) // 8
    cv2.rectangle(img, (x0 + inset, y0), (x1 - inset, bed), s.kind.colour, -1)
    cv2.rectangle(
        img, (x0 + 2 * inset, y0 + 1), (x1 - 2 * inset, (2 * y0 + bed) // 3), (70, 90, 110), -1
    )
    cv2.rectangle(img, (x0, bed), (x1, y1 - (y1 - bed) // 3), (60, 60, 70), -1)
    wh = max(1, (y1 - bed) // 3)
    for xw in (x0 + wh, x1 - wh):
        cv2.circle(img, (xw, y1 - wh), wh, (20, 20, 20), -1)


def _tall(img: np.ndarray, s: Seen) -> None:
    """A tree or a lamp post: a trunk or pole under a crown or lamp head.

    (``render._shape("tall")`` passes its trunk to ``cv2.rectangle`` as an (x, y, w, h)
    rectangle and so paints a wide block; the street drives keep that look, these do not.)"""
    x0, y0, x1, y1 = (round(v) for v in s.box)
    xm = (x0 + x1) // 2
    half = max(0, (x1 - x0) // 10)
    cv2.rectangle(img, (xm - half, (y0 + y1) // 2), (xm + half, y1), (90, 70, 50), -1)
    if s.kind.label == "lamp post":
        cv2.rectangle(img, (x0, y0), (x1, y0 + max(1, (y1 - y0) // 12)), s.kind.colour, -1)
        cv2.rectangle(img, (xm - half, y0), (xm + half, y1), s.kind.colour, -1)
        return
    axes = (max(1, (x1 - x0) // 2), max(1, (y1 - y0) // 3))
    cv2.ellipse(img, (xm, (y0 * 2 + y1) // 3), axes, 0, 0, 360, s.kind.colour, -1)


def ctx_frame(d: CtxDrive, t: float, seen: list[Seen], rng: np.random.Generator) -> np.ndarray:
    """The front camera's image at ``t`` with everything in ``seen`` (far to near)."""
    img = np.empty((H, W, 3), np.uint8)
    _ground(img, d, d.ego.z(t))
    for s in seen:
        label = s.kind.label
        if label.endswith("traffic light"):
            _signal(img, s)
        elif label.startswith("police officer"):
            _officer(img, s)
        elif label == "traffic cone":
            _cone(img, s.box, s.kind.colour)
        elif label == "truck":
            _truck(img, s)
        elif s.kind.shape == "tall":
            _tall(img, s)
        else:
            _shape(img, s.kind.shape, s.box, s.kind.colour)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


__all__ = ["ctx_frame"]
