"""OpenCV drawings of the driving world: road, scenery, signs, lights, vehicles, strange objects.

Every object is drawn inside the pixel box :mod:`drive_world` projects for it,
so the box perception reports is the box a reviewer sees. Images are RGB.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

from logscan_samplegen.draw import (
    SHIFT,
    Color,
    circle,
    ellipse,
    octagon,
    poly,
    pt,
    rect,
    scale,
    text,
)
from logscan_samplegen.drive_world import (
    CAM_HEIGHT,
    FOCAL,
    HORIZON,
    LANE_W,
    ROAD_LEFT,
    ROAD_RIGHT,
    WALK_W,
    DriveWorld,
    H,
    Seen,
    Thing,
    W,
    project,
)
from logscan_samplegen.render_strange import (
    draw_airplane,
    draw_boat,
    draw_elephant,
    draw_robot,
    draw_train,
)

STOP_AD = "STOP & SHOP"


def draw_stop_sign(img: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    cx, cy, r = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2
    octagon(img, cx, cy, r, (245, 245, 245))
    octagon(img, cx, cy, r * 0.88, (200, 20, 25))
    text(img, "STOP", cx, cy, r * 1.45, (255, 255, 255))


def draw_light_housing(
    img: np.ndarray, x0: float, y0: float, x1: float, y1: float, state: str
) -> None:
    rect(img, x0, y0, x1, y1, (25, 25, 25))
    w, h = x1 - x0, y1 - y0
    lamps = (
        ("red", (255, 40, 30), (80, 20, 20)),
        ("yellow", (255, 210, 30), (80, 70, 20)),
        ("green", (40, 255, 90), (20, 70, 30)),
    )
    for k, (name, on, off) in enumerate(lamps):
        cy = y0 + h * (k + 0.5) / 3
        r = min(w * 0.36, h / 7.5)
        if name == state and r > 1.2:
            circle(img, (x0 + x1) / 2, cy, r * 1.35, scale(on, 0.45))  # glow
        circle(img, (x0 + x1) / 2, cy, r, on if name == state else off)


def draw_car(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    """A car seen from behind: body, cabin with rear window, lights, wheels."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.06 * w, y1 - 0.18 * h, x0 + 0.26 * w, y1, (20, 20, 20))
    rect(img, x1 - 0.26 * w, y1 - 0.18 * h, x1 - 0.06 * w, y1, (20, 20, 20))
    poly(
        img,
        [
            (x0 + 0.17 * w, y0 + 0.45 * h),
            (x0 + 0.26 * w, y0),
            (x1 - 0.26 * w, y0),
            (x1 - 0.17 * w, y0 + 0.45 * h),
        ],
        color,
    )
    poly(
        img,
        [
            (x0 + 0.23 * w, y0 + 0.42 * h),
            (x0 + 0.30 * w, y0 + 0.08 * h),
            (x1 - 0.30 * w, y0 + 0.08 * h),
            (x1 - 0.23 * w, y0 + 0.42 * h),
        ],
        (90, 120, 150),
    )
    rect(img, x0, y0 + 0.42 * h, x1, y1 - 0.12 * h, color)
    rect(img, x0 + 0.04 * w, y0 + 0.52 * h, x0 + 0.2 * w, y0 + 0.64 * h, (230, 30, 30))
    rect(img, x1 - 0.2 * w, y0 + 0.52 * h, x1 - 0.04 * w, y0 + 0.64 * h, (230, 30, 30))
    rect(img, x0 + 0.38 * w, y0 + 0.66 * h, x1 - 0.38 * w, y0 + 0.76 * h, (235, 235, 200))


def draw_truck(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    """A box truck from behind: tall cargo box with doors, bumper, wheels."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.05 * w, y1 - 0.12 * h, x0 + 0.25 * w, y1, (20, 20, 20))
    rect(img, x1 - 0.25 * w, y1 - 0.12 * h, x1 - 0.05 * w, y1, (20, 20, 20))
    rect(img, x0, y0, x1, y1 - 0.16 * h, color)
    rect(img, x0 + 0.49 * w, y0 + 0.05 * h, x0 + 0.51 * w, y1 - 0.2 * h, (60, 60, 60))
    rect(img, x0, y1 - 0.2 * h, x1, y1 - 0.12 * h, (70, 70, 70))
    rect(img, x0 + 0.03 * w, y1 - 0.3 * h, x0 + 0.13 * w, y1 - 0.24 * h, (230, 30, 30))
    rect(img, x1 - 0.13 * w, y1 - 0.3 * h, x1 - 0.03 * w, y1 - 0.24 * h, (230, 30, 30))


def draw_flatbed(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    """A flatbed truck from behind: the cab at the far end, an open deck with stake posts."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.16 * w, y0, x1 - 0.16 * w, y0 + 0.56 * h, color)
    rect(img, x0 + 0.24 * w, y0 + 0.07 * h, x1 - 0.24 * w, y0 + 0.26 * h, (90, 120, 150))
    rect(img, x0, y0 + 0.3 * h, x0 + 0.05 * w, y0 + 0.6 * h, (70, 70, 70))
    rect(img, x1 - 0.05 * w, y0 + 0.3 * h, x1, y0 + 0.6 * h, (70, 70, 70))
    rect(img, x0, y0 + 0.52 * h, x1, y0 + 0.6 * h, (165, 130, 90))
    rect(img, x0, y0 + 0.6 * h, x1, y0 + 0.72 * h, (110, 85, 55))
    for k in range(6):
        stripe = (235, 235, 235) if k % 2 else (220, 40, 40)
        rect(
            img,
            x0 + (0.2 + 0.1 * k) * w,
            y0 + 0.64 * h,
            x0 + (0.3 + 0.1 * k) * w,
            y0 + 0.69 * h,
            stripe,
        )
    rect(img, x0, y0 + 0.72 * h, x1, y0 + 0.8 * h, (60, 60, 60))
    rect(img, x0 + 0.05 * w, y0 + 0.76 * h, x0 + 0.25 * w, y1, (20, 20, 20))
    rect(img, x1 - 0.25 * w, y0 + 0.76 * h, x1 - 0.05 * w, y1, (20, 20, 20))
    rect(img, x0 + 0.02 * w, y0 + 0.62 * h, x0 + 0.1 * w, y0 + 0.7 * h, (230, 30, 30))
    rect(img, x1 - 0.1 * w, y0 + 0.62 * h, x1 - 0.02 * w, y0 + 0.7 * h, (230, 30, 30))


def draw_building(
    img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color
) -> None:
    w, h = x1 - x0, y1 - y0
    rect(img, x0, y0, x1, y1, color)
    rect(
        img,
        x0 - 0.02 * w,
        y0 - 0.04 * h,
        x1 + 0.02 * w,
        y0 + 0.03 * h,
        scale(color, 0.6),
    )
    cols, rows = 4, max(2, round(h / max(w, 1) * 4))
    for r in range(rows):
        for c in range(cols):
            wx0 = x0 + w * (0.08 + c * 0.23)
            wy0 = y0 + h * (0.1 + r * 0.8 / rows)
            rect(img, wx0, wy0, wx0 + 0.13 * w, wy0 + 0.45 * h / rows, (170, 200, 225))
    rect(img, x0 + 0.42 * w, y1 - 0.18 * h, x0 + 0.58 * w, y1, (90, 60, 40))


def draw_tree(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.44 * w, y0 + 0.5 * h, x0 + 0.56 * w, y1, (100, 70, 40))
    ellipse(img, (x0 + x1) / 2, y0 + 0.33 * h, w * 0.5, h * 0.33, color)
    ellipse(
        img,
        x0 + 0.35 * w,
        y0 + 0.25 * h,
        w * 0.25,
        h * 0.2,
        scale(color, 1.2),
    )


def draw_pedestrian(
    img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color, t: float
) -> None:
    w, h = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2
    circle(img, cx, y0 + 0.09 * h, 0.09 * h, (230, 190, 160))
    rect(img, cx - 0.35 * w, y0 + 0.2 * h, cx + 0.35 * w, y0 + 0.55 * h, color)
    swing = 0.15 * w * np.sin(t * 6)
    poly(
        img,
        [
            (cx - 0.3 * w, y0 + 0.55 * h),
            (cx - 0.02 * w, y0 + 0.55 * h),
            (cx - 0.1 * w + swing, y1),
            (cx - 0.3 * w + swing, y1),
        ],
        (40, 40, 70),
    )
    poly(
        img,
        [
            (cx + 0.02 * w, y0 + 0.55 * h),
            (cx + 0.3 * w, y0 + 0.55 * h),
            (cx + 0.3 * w - swing, y1),
            (cx + 0.1 * w - swing, y1),
        ],
        (40, 40, 70),
    )


def draw_billboard(
    img: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    color: Color,
    ad: str,
    graphic: bool,
) -> None:
    """A roadside billboard on two posts: an ad, or the stop-sign ad of the anomalous class."""
    w, h = x1 - x0, y1 - y0
    post_bottom = y1 + h  # the panel sits one panel-height above the ground
    rect(img, x0 + 0.2 * w, y1, x0 + 0.24 * w, post_bottom, (80, 80, 80))
    rect(img, x1 - 0.24 * w, y1, x1 - 0.2 * w, post_bottom, (80, 80, 80))
    rect(img, x0 - 0.02 * w, y0 - 0.04 * h, x1 + 0.02 * w, y1 + 0.04 * h, (235, 235, 235))
    rect(img, x0, y0, x1, y1, color)
    if graphic:
        text(img, "STOP", x0 + 0.68 * w, y0 + 0.32 * h, 0.5 * w, (255, 255, 255))
        text(img, "& SHOP", x0 + 0.68 * w, y0 + 0.68 * h, 0.5 * w, (255, 230, 80))
    else:
        text(img, ad, (x0 + x1) / 2, (y0 + y1) / 2, 0.7 * w, (255, 255, 255))


def draw_poster(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, graphic: bool) -> None:
    """A sidewalk advertising stand: framed poster on two short legs (an ad, or a stop-sign picture)."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.1 * w, y1, x0 + 0.16 * w, y1 + 0.15 * h, (60, 60, 60))
    rect(img, x1 - 0.16 * w, y1, x1 - 0.1 * w, y1 + 0.15 * h, (60, 60, 60))
    rect(img, x0, y0, x1, y1, (50, 50, 55))
    rect(img, x0 + 0.06 * w, y0 + 0.05 * h, x1 - 0.06 * w, y1 - 0.05 * h, (250, 240, 210))
    text(img, "DRIVE", (x0 + x1) / 2, y0 + 0.15 * h, 0.7 * w, (40, 40, 120))
    text(img, "SAFE", (x0 + x1) / 2, y0 + 0.86 * h, 0.55 * w, (40, 40, 120))
    if not graphic:  # a plain ad: a coffee cup
        rect(img, x0 + 0.3 * w, y0 + 0.38 * h, x1 - 0.3 * w, y0 + 0.7 * h, (150, 90, 50))
        rect(img, x0 + 0.27 * w, y0 + 0.34 * h, x1 - 0.27 * w, y0 + 0.39 * h, (90, 50, 30))


# ---------------------------------------------------------------- background


def _ground_y(z: float) -> float:
    return HORIZON + FOCAL * CAM_HEIGHT / z


def _band(
    img: np.ndarray, xa: float, xb: float, s_a: float, s_b: float, ego_s: float, color: Color
) -> None:
    """Fill the ground quad between lateral xa..xb and road distances s_a..s_b."""
    za, zb = max(s_a - ego_s, 0.8), s_b - ego_s
    if zb <= 0.8:
        return
    pts = [project(xa, 0.0, za), project(xb, 0.0, za), project(xb, 0.0, zb), project(xa, 0.0, zb)]
    poly(img, pts, color)


@cache
def _sky_and_grass() -> np.ndarray:
    """The static backdrop: a sky gradient above the horizon, grass below."""
    img = np.zeros((H, W, 3), dtype=np.uint8)
    for y in range(int(HORIZON) + 1):
        k = y / HORIZON
        img[y, :] = (int(110 + 80 * k), int(160 + 60 * k), int(230 + 20 * k))
    img[int(HORIZON) + 1 :, :] = (95, 150, 70)
    img.setflags(write=False)
    return img


def draw_background(img: np.ndarray, world: DriveWorld, ego_s: float) -> None:
    """Sky, grass, sidewalks, road, lane markings, intersections, stop lines."""
    img[:] = _sky_and_grass()
    far = ego_s + 400.0
    _band(img, ROAD_LEFT - WALK_W, ROAD_LEFT, ego_s, far, ego_s, (175, 175, 170))
    _band(img, ROAD_RIGHT, ROAD_RIGHT + WALK_W, ego_s, far, ego_s, (175, 175, 170))
    _band(img, ROAD_LEFT, ROAD_RIGHT, ego_s, far, ego_s, (80, 80, 85))
    for s in world.intersections:
        _band(img, -60.0, 60.0, s - 2.0, s + 8.0, ego_s, (80, 80, 85))
    for x in (ROAD_LEFT + 0.15, ROAD_RIGHT - 0.15):
        _band(img, x - 0.08, x + 0.08, ego_s, far, ego_s, (235, 235, 235))
    dash0 = np.floor(ego_s / 9.0) * 9.0
    for k in range(45):
        s = dash0 + k * 9.0
        if any(a - 4 < s < a + 9 for a in world.intersections):
            continue
        _band(img, -LANE_W / 2 - 0.08, -LANE_W / 2 + 0.08, s, s + 3.0, ego_s, (240, 240, 240))
    for s in world.stop_lines:
        _band(img, -LANE_W / 2, ROAD_RIGHT, s - 0.25, s + 0.25, ego_s, (245, 245, 245))


def draw_seen(img: np.ndarray, item: Seen, t: float) -> None:
    """Draw one object at its projected box (poles and parts included)."""
    th: Thing = item.thing
    x0, y0, x1, y1 = item.box
    if th.kind == "pole":
        rect(img, x0, y0, x1 + 0.5, y1, th.color)
    elif th.kind == "light_pole":
        rect(img, x0, y0, x1 + 0.5, y1, th.color)
        ax, _ = project(-0.2, th.h, item.depth)
        rect(img, ax, y0, x0, y0 + max(1.0, (y1 - y0) * 0.03), th.color)
    elif th.kind == "stop_sign":
        draw_stop_sign(img, x0, y0, x1, y1)
    elif th.kind == "traffic_light":
        if th.anomaly:  # lashed to a pallet on a truck bed, just below its box
            w, h = x1 - x0, y1 - y0
            rect(img, x0 - 0.3 * w, y1, x1 + 0.3 * w, y1 + 0.08 * h, (150, 110, 60))
            for sx, ex in ((x0 + 0.1 * w, x0 - 0.25 * w), (x1 - 0.1 * w, x1 + 0.25 * w)):
                cv2.line(
                    img,
                    pt(sx, y0 + 0.15 * h),
                    pt(ex, y1 + 0.06 * h),
                    (230, 190, 40),
                    1,
                    cv2.LINE_AA,
                    SHIFT,
                )
        draw_light_housing(img, x0, y0, x1, y1, th.light_state(t))
    elif th.kind == "car":
        draw_car(img, x0, y0, x1, y1, th.color)
    elif th.kind == "truck":
        draw_truck(img, x0, y0, x1, y1, th.color)
    elif th.kind == "flatbed":
        draw_flatbed(img, x0, y0, x1, y1, th.color)
    elif th.kind == "building":
        draw_building(img, x0, y0, x1, y1, th.color)
    elif th.kind == "tree":
        draw_tree(img, x0, y0, x1, y1, th.color)
    elif th.kind == "pedestrian":
        draw_pedestrian(img, x0, y0, x1, y1, th.color, t)
    elif th.kind == "billboard":
        draw_billboard(img, x0, y0, x1, y1, th.color, th.variant, graphic=th.variant == STOP_AD)
    elif th.kind == "poster":
        draw_poster(img, x0, y0, x1, y1, graphic=th.variant == "poster")
    elif th.kind == "airplane":
        draw_airplane(img, x0, y0, x1, y1)
    elif th.kind == "boat":
        draw_boat(img, x0, y0, x1, y1)
    elif th.kind == "elephant":
        draw_elephant(img, x0, y0, x1, y1, t)
    elif th.kind == "robot":
        draw_robot(img, x0, y0, x1, y1, t)
    elif th.kind == "train":
        draw_train(img, x0, y0, x1, y1)


def render_frame(world: DriveWorld, t: float) -> tuple[np.ndarray, list[Seen]]:
    """The camera image (RGB) at ``t`` seconds and the objects in front of the camera."""
    img = np.zeros((H, W, 3), dtype=np.uint8)
    ego_s, _ = world.ego_at(t)
    draw_background(img, world, ego_s)
    seen = world.seen(t)
    for item in seen:
        if item.box[2] - item.box[0] < 0.6 and item.box[3] - item.box[1] < 0.6:
            continue  # sub-pixel: nothing to draw
        if item.box[2] < -5 or item.box[0] > W + 5 or item.box[3] < 0 or item.box[1] > H:
            continue
        draw_seen(img, item, t)
    return img, seen


__all__ = ["render_frame"]
