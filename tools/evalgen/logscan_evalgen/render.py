"""Where each object is at a time, and the frames drawn from that (small, plain shapes)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from logscan_evalgen.tasks import COLOURS, Episode
from logscan_evalgen.world import HORIZON, MH, MW, Drive, H, Placed, W

Box = tuple[float, float, float, float]


def _clip(b: Box, w: int = W, h: int = H) -> Box | None:
    x0, y0, x1, y1 = (
        max(0.0, b[0]),
        max(0.0, b[1]),
        min(float(w - 1), b[2]),
        min(float(h - 1), b[3]),
    )
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return (round(x0, 1), round(y0, 1), round(x1, 1), round(y1, 1))


def drive_box(o: Placed, t: float, boxes: dict[str, Box]) -> Box | None:
    """The object's image box at ``t`` (None out of view); ``boxes`` holds carriers' boxes."""
    if not o.t_in <= t <= o.t_out:
        return None
    p = (t - o.t_in) / max(1e-6, o.t_out - o.t_in)
    bw, bh = o.kind.size
    if o.kind.placement == "carried":
        cb = boxes.get(o.carrier or "")
        if cb is None:
            return None
        cw = cb[2] - cb[0]
        s = cw / 40.0
        w, h = bw * s, bh * s
        cx = (cb[0] + cb[2]) / 2
        return _clip((cx - w / 2, cb[1] + 1, cx + w / 2, cb[1] + 1 + h))
    if o.kind.placement == "lane":
        s = 0.55 + 0.12 * math.sin(2 * math.pi * (t - o.t_in) / 7.0)
        w, h = bw * s, bh * s
        cx = W / 2 + o.side * 42 + 3 * math.sin(t)
        bottom = HORIZON + 34 + 8 * s
        return _clip((cx - w / 2, bottom - h, cx + w / 2, bottom))
    s = 0.2 + 0.8 * p**1.5
    w, h = bw * s, bh * s
    if o.kind.placement == "verge":
        cx = W / 2 + o.side * (16 + 78 * s)
        bottom = HORIZON + (H - HORIZON) * (0.08 + 0.7 * s)
    elif o.kind.placement == "overhead":
        cx = W / 2 + o.side * (6 + 20 * s) + 12
        bottom = HORIZON - 4 - 22 * s
    else:  # on the road surface, in the ego lane
        cx = W / 2 + 4
        bottom = HORIZON + (H - HORIZON) * (0.12 + 0.8 * s)
    return _clip((cx - w / 2, bottom - h, cx + w / 2, bottom))


def drive_boxes(d: Drive, t: float) -> list[tuple[Placed, Box]]:
    """Every object in view at ``t`` with its box, carriers before what they carry."""
    boxes: dict[str, Box] = {}
    out: list[tuple[Placed, Box]] = []
    for o in sorted(d.objects, key=lambda o: o.kind.placement == "carried"):
        b = drive_box(o, t, boxes)
        if b is not None:
            boxes[o.track] = b
            out.append((o, b))
    return out


def _shape(img: np.ndarray, shape: str, b: Box, colour: tuple[int, int, int]) -> None:
    x0, y0, x1, y1 = (round(v) for v in b)
    c = tuple(int(v) for v in colour)
    if shape == "tall":
        cv2.rectangle(
            img, ((x0 + x1) // 2 - 1, (y0 + y1) // 2, (x0 + x1) // 2 + 1, y1), (90, 70, 50), -1
        )
        cv2.ellipse(
            img,
            ((x0 + x1) // 2, (y0 * 2 + y1) // 3),
            (max(1, (x1 - x0) // 2), max(1, (y1 - y0) // 3)),
            0,
            0,
            360,
            c,
            -1,
        )
    elif shape == "light":
        cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
        r = max(1, (x1 - x0) // 3)
        for k, lc in enumerate(((220, 30, 30), (230, 200, 30), (30, 200, 60))):
            cy = y0 + (k * 2 + 1) * (y1 - y0) // 6
            cv2.circle(img, ((x0 + x1) // 2, cy), r, lc, -1)
    elif shape == "sign":
        cv2.line(
            img,
            (
                (x0 + x1) // 2,
                (y0 + y1) // 2,
            ),
            ((x0 + x1) // 2, y1),
            (110, 110, 110),
            1,
        )
        rr = max(2, (x1 - x0) // 2)
        cv2.circle(img, ((x0 + x1) // 2, y0 + rr), rr, (220, 30, 30), -1)
        cv2.circle(img, ((x0 + x1) // 2, y0 + rr), max(1, rr - 2), c, -1)
    elif shape == "round":
        cv2.ellipse(
            img,
            ((x0 + x1) // 2, (y0 + y1) // 2),
            (max(1, (x1 - x0) // 2), max(1, (y1 - y0) // 2)),
            0,
            0,
            360,
            c,
            -1,
        )
    elif shape == "person":
        cv2.circle(
            img, ((x0 + x1) // 2, y0 + (x1 - x0) // 2), max(1, (x1 - x0) // 2), (230, 190, 160), -1
        )
        cv2.rectangle(img, (x0, y0 + (x1 - x0)), (x1, y1), c, -1)
    elif shape == "animal":
        cv2.ellipse(
            img,
            ((x0 + x1) // 2, (y0 * 2 + y1) // 3 + 2),
            (max(1, (x1 - x0) // 2), max(1, (y1 - y0) // 3)),
            0,
            0,
            360,
            c,
            -1,
        )
        for fx in (0.2, 0.4, 0.6, 0.8):
            lx = int(x0 + fx * (x1 - x0))
            cv2.line(img, (lx, (y0 + y1) // 2), (lx, y1), c, 1)
        cv2.circle(img, (x1, y0 + 2), max(1, (y1 - y0) // 5), (250, 250, 250), -1)
    elif shape == "flat":
        cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
        cv2.rectangle(img, (x0, y0), (x1, y1), (60, 60, 60), 1)
    else:
        cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
        cv2.rectangle(img, (x0 + 2, y0 + 2), (x1 - 2, (y0 * 2 + y1) // 3), (70, 90, 110), -1)


def drive_frame(
    d: Drive, t: float, seen: list[tuple[Placed, Box]], rng: np.random.Generator
) -> np.ndarray:
    img = np.empty((H, W, 3), np.uint8)
    img[:HORIZON] = (150, 190, 230)
    img[HORIZON:] = (95, 140, 80)
    road = np.array([[W // 2 - 10, HORIZON], [W // 2 + 10, HORIZON], [W - 8, H], [8, H]], np.int32)
    cv2.fillPoly(img, [road], (90, 90, 95))
    for k in range(8):  # lane dashes moving towards the camera
        f = ((k / 8.0) + t * 0.35) % 1.0
        y = int(HORIZON + (H - HORIZON) * f**1.6)
        cv2.line(img, (W // 2, y), (W // 2, min(H - 1, y + 2 + int(8 * f))), (235, 235, 235), 1)
    for o, b in sorted(seen, key=lambda ob: (ob[0].kind.placement == "carried", ob[1][3])):
        _shape(img, o.kind.shape, b, o.kind.colour)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- manipulation


def manip_layout(e: Episode, t: float) -> list[tuple[str, str, str, str, Box]]:
    """(role, label, shape, colour, box) of every object on the table at ``t``.

    Two target blocks travel into the target bowl over the episode; a decoy block and
    a decoy bowl stay put; the distractor is in view from ``t_in`` to ``t_out``.
    """
    rnd = np.random.default_rng(e.seed)
    bowl_c = (int(rnd.integers(110, 150)), int(rnd.integers(40, 60)))
    decoy_bowl_c = (int(rnd.integers(40, 70)), int(rnd.integers(90, 115)))
    out: list[tuple[str, str, str, str, Box]] = []
    r = 16
    out.append(
        (
            "task",
            f"{e.bowl} bowl",
            "bowl",
            e.bowl,
            (bowl_c[0] - r, bowl_c[1] - r, bowl_c[0] + r, bowl_c[1] + r),
        )
    )
    out.append(
        (
            "decoy",
            f"{e.decoy_bowl} bowl",
            "bowl",
            e.decoy_bowl,
            (decoy_bowl_c[0] - r, decoy_bowl_c[1] - r, decoy_bowl_c[0] + r, decoy_bowl_c[1] + r),
        )
    )
    for k in range(2):
        sx, sy = 30 + 30 * k + int(rnd.integers(0, 10)), 110 + int(rnd.integers(0, 15))
        start, done = 1.0 + 3.0 * k, 3.5 + 3.0 * k
        f = min(1.0, max(0.0, (t - start) / (done - start)))
        x = sx + f * (bowl_c[0] - 6 + 6 * k - sx)
        y = sy + f * (bowl_c[1] - sy)
        out.append(("task", f"{e.block} block", "block", e.block, (x - 6, y - 6, x + 6, y + 6)))
    dx, dy = 150 + int(rnd.integers(0, 20)), 110 + int(rnd.integers(0, 15))
    out.append(
        (
            "decoy",
            f"{e.decoy_block} block",
            "block",
            e.decoy_block,
            (dx - 6, dy - 6, dx + 6, dy + 6),
        )
    )
    if e.distractor is not None and e.t_in <= t <= e.t_out:
        cx, cy = 95 + int(rnd.integers(-10, 10)), 95 + int(rnd.integers(-8, 8))
        sz = {"disc": (14, 14), "cube": (7, 7), "bar": (16, 6), "ring": (10, 10), "stick": (20, 3)}[
            e.distractor.shape
        ]
        out.append(
            (
                "distractor",
                f"{e.distractor.colour} {e.distractor.noun}",
                e.distractor.shape,
                e.distractor.colour,
                (cx - sz[0], cy - sz[1], cx + sz[0], cy + sz[1]),
            )
        )
    return [(a, b, c, d, tuple(round(v, 1) for v in bx)) for a, b, c, d, bx in out]  # type: ignore[misc]


def manip_frame(
    layout: list[tuple[str, str, str, str, Box]], rng: np.random.Generator
) -> np.ndarray:
    img = np.empty((MH, MW, 3), np.uint8)
    img[:] = (185, 160, 120)
    for _role, _label, shape, colour, b in layout:
        c = COLOURS[colour]
        x0, y0, x1, y1 = (round(v) for v in b)
        cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
        if shape == "bowl":
            cv2.circle(img, (cx, cy), (x1 - x0) // 2, c, -1)
            cv2.circle(img, (cx, cy), (x1 - x0) // 2 - 4, tuple(int(v * 0.7) for v in c), -1)
        elif shape == "disc":
            cv2.circle(img, (cx, cy), (x1 - x0) // 2, c, -1)
            cv2.circle(img, (cx, cy), 2, (250, 250, 250), -1)
        elif shape == "ring":
            cv2.circle(img, (cx, cy), (x1 - x0) // 2, c, 2)
        else:
            cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
            if shape == "cube":
                cv2.rectangle(img, (x0, y0), (x1, y1), (40, 40, 40), 1)
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
