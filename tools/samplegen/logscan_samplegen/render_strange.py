"""Drawings of the strange objects of the paper's fifth driving class.

Airplane, boat, elephant, robot and train, drawn side-on (cartoon-like, as
the paper's simulator assets were) inside the pixel box perception reports.
"""

from __future__ import annotations

import numpy as np

from logscan_samplegen.draw import circle, ellipse, poly, rect


def draw_airplane(img: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    """A small airliner side-on: fuselage, wing, tail fin, windows, gear."""
    w, h = x1 - x0, y1 - y0
    poly(
        img,
        [
            (x0 + 0.02 * w, y0 + 0.05 * h),
            (x0 + 0.14 * w, y0 + 0.05 * h),
            (x0 + 0.26 * w, y0 + 0.5 * h),
            (x0 + 0.08 * w, y0 + 0.5 * h),
        ],
        (200, 40, 40),
    )
    ellipse(img, x0 + 0.5 * w, y0 + 0.55 * h, 0.48 * w, 0.17 * h, (240, 240, 245))
    poly(
        img,
        [
            (x0 + 0.38 * w, y0 + 0.62 * h),
            (x0 + 0.58 * w, y0 + 0.62 * h),
            (x0 + 0.45 * w, y0 + 0.85 * h),
            (x0 + 0.3 * w, y0 + 0.85 * h),
        ],
        (190, 190, 200),
    )
    for k in range(8):
        circle(img, x0 + (0.25 + k * 0.08) * w, y0 + 0.5 * h, 0.03 * h, (60, 90, 140))
    rect(img, x0 + 0.3 * w, y0 + 0.7 * h, x0 + 0.32 * w, y1 - 0.08 * h, (60, 60, 60))
    rect(img, x0 + 0.78 * w, y0 + 0.7 * h, x0 + 0.8 * w, y1 - 0.08 * h, (60, 60, 60))
    circle(img, x0 + 0.31 * w, y1 - 0.07 * h, 0.07 * h, (20, 20, 20))
    circle(img, x0 + 0.79 * w, y1 - 0.07 * h, 0.07 * h, (20, 20, 20))


def draw_boat(img: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    """A sailboat on a road trailer: hull, cabin, mast and sail."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0 + 0.1 * w, y1 - 0.15 * h, x1 - 0.1 * w, y1 - 0.1 * h, (70, 70, 70))
    circle(img, x0 + 0.3 * w, y1 - 0.07 * h, 0.07 * h, (20, 20, 20))
    circle(img, x1 - 0.3 * w, y1 - 0.07 * h, 0.07 * h, (20, 20, 20))
    poly(
        img,
        [
            (x0, y0 + 0.55 * h),
            (x1, y0 + 0.55 * h),
            (x1 - 0.15 * w, y1 - 0.15 * h),
            (x0 + 0.1 * w, y1 - 0.15 * h),
        ],
        (245, 245, 245),
    )
    rect(img, x0 + 0.05 * w, y0 + 0.63 * h, x1 - 0.05 * w, y0 + 0.68 * h, (30, 70, 160))
    rect(img, x0 + 0.35 * w, y0 + 0.42 * h, x0 + 0.65 * w, y0 + 0.55 * h, (220, 220, 210))
    rect(img, x0 + 0.49 * w, y0, x0 + 0.51 * w, y0 + 0.55 * h, (120, 90, 60))
    poly(
        img,
        [
            (x0 + 0.52 * w, y0 + 0.03 * h),
            (x0 + 0.52 * w, y0 + 0.5 * h),
            (x0 + 0.85 * w, y0 + 0.5 * h),
        ],
        (250, 250, 240),
    )


def draw_elephant(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, t: float) -> None:
    """A grey elephant side-on: body, head, ear, trunk, tusk, four legs."""
    w, h = x1 - x0, y1 - y0
    g, dark = (135, 135, 140), (110, 110, 115)
    step = 0.03 * w * np.sin(t * 3)
    for lx, sgn in ((0.2, 1), (0.32, -1), (0.55, 1), (0.67, -1)):
        rect(
            img,
            x0 + (lx + sgn * step / w) * w,
            y0 + 0.55 * h,
            x0 + (lx + 0.1) * w + sgn * step,
            y1,
            dark if sgn < 0 else g,
        )
    ellipse(img, x0 + 0.45 * w, y0 + 0.45 * h, 0.34 * w, 0.27 * h, g)
    ellipse(img, x0 + 0.8 * w, y0 + 0.35 * h, 0.14 * w, 0.18 * h, g)
    ellipse(img, x0 + 0.72 * w, y0 + 0.38 * h, 0.09 * w, 0.2 * h, dark)
    poly(
        img,
        [
            (x0 + 0.86 * w, y0 + 0.4 * h),
            (x0 + 0.95 * w, y0 + 0.45 * h),
            (x0 + 0.97 * w, y0 + 0.9 * h),
            (x0 + 0.91 * w, y0 + 0.9 * h),
            (x0 + 0.87 * w, y0 + 0.55 * h),
        ],
        g,
    )
    poly(
        img,
        [
            (x0 + 0.84 * w, y0 + 0.5 * h),
            (x0 + 0.96 * w, y0 + 0.58 * h),
            (x0 + 0.85 * w, y0 + 0.55 * h),
        ],
        (245, 240, 225),
    )
    circle(img, x0 + 0.83 * w, y0 + 0.3 * h, 0.02 * h, (20, 20, 20))
    poly(
        img,
        [
            (x0 + 0.1 * w, y0 + 0.4 * h),
            (x0 + 0.05 * w, y0 + 0.65 * h),
            (x0 + 0.07 * w, y0 + 0.65 * h),
        ],
        dark,
    )


def draw_robot(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, t: float) -> None:
    """A boxy humanoid robot: antenna, head with eyes, torso panel, arms, legs."""
    w, h = x1 - x0, y1 - y0
    metal, dark = (170, 180, 195), (90, 95, 110)
    cx = (x0 + x1) / 2
    rect(img, cx - 0.01 * w - 0.02 * w, y0, cx + 0.03 * w, y0 + 0.08 * h, dark)
    circle(img, cx, y0 + 0.03 * h, min(0.05 * w, 0.03 * h), (255, 60, 60))
    rect(img, cx - 0.25 * w, y0 + 0.08 * h, cx + 0.25 * w, y0 + 0.25 * h, metal)
    circle(img, cx - 0.1 * w, y0 + 0.16 * h, 0.06 * w, (60, 220, 255))
    circle(img, cx + 0.1 * w, y0 + 0.16 * h, 0.06 * w, (60, 220, 255))
    rect(img, cx - 0.35 * w, y0 + 0.28 * h, cx + 0.35 * w, y0 + 0.6 * h, metal)
    rect(img, cx - 0.18 * w, y0 + 0.33 * h, cx + 0.18 * w, y0 + 0.45 * h, (60, 70, 90))
    arm = 0.04 * h * np.sin(t * 2)
    rect(img, x0, y0 + 0.3 * h + arm, x0 + 0.13 * w, y0 + 0.58 * h + arm, dark)
    rect(img, x1 - 0.13 * w, y0 + 0.3 * h - arm, x1, y0 + 0.58 * h - arm, dark)
    rect(img, cx - 0.28 * w, y0 + 0.6 * h, cx - 0.06 * w, y1, dark)
    rect(img, cx + 0.06 * w, y0 + 0.6 * h, cx + 0.28 * w, y1, dark)


def draw_train(img: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    """A passenger train car side-on on rails: windows, doors, stripe, wheels."""
    w, h = x1 - x0, y1 - y0
    rect(img, x0, y1 - 0.05 * h, x1, y1, (90, 70, 50))
    rect(img, x0, y0, x1, y1 - 0.18 * h, (200, 40, 40))
    rect(img, x0, y0 + 0.62 * h, x1, y0 + 0.7 * h, (245, 220, 60))
    for k in range(9):
        wx = x0 + (0.04 + k * 0.107) * w
        rect(img, wx, y0 + 0.18 * h, wx + 0.07 * w, y0 + 0.45 * h, (170, 210, 235))
    rect(img, x0, y0, x1, y0 + 0.07 * h, (70, 70, 75))
    for k in range(6):
        circle(img, x0 + (0.08 + k * 0.168) * w, y1 - 0.12 * h, 0.08 * h, (30, 30, 30))


__all__ = ["draw_airplane", "draw_boat", "draw_elephant", "draw_robot", "draw_train"]
