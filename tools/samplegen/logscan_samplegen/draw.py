"""OpenCV drawing primitives shared by the renderers: sub-pixel, anti-aliased, RGB.

Coordinates are float pixels; shapes are drawn with ``cv2`` fixed-point
``shift`` so that objects move smoothly as they grow with perspective.
"""

from __future__ import annotations

import cv2
import numpy as np

Color = tuple[int, int, int]
SHIFT = 4
_ONE = 1 << SHIFT


def scale(c: Color, k: float) -> Color:
    """``c`` brightened (k > 1) or darkened (k < 1), clipped to 255."""
    return min(255, int(c[0] * k)), min(255, int(c[1] * k)), min(255, int(c[2] * k))


def pt(x: float, y: float) -> tuple[int, int]:
    """A float pixel as cv2 fixed-point coordinates."""
    return round(x * _ONE), round(y * _ONE)


def rect(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
    """Fill an axis-aligned rectangle."""
    pts = np.array([pt(x0, y0), pt(x1, y0), pt(x1, y1), pt(x0, y1)], dtype=np.int32)
    cv2.fillConvexPoly(img, pts, color, cv2.LINE_AA, SHIFT)


def poly(img: np.ndarray, pts: list[tuple[float, float]], color: Color) -> None:
    """Fill a polygon."""
    arr = np.array([pt(x, y) for x, y in pts], dtype=np.int32)
    cv2.fillPoly(img, [arr], color, cv2.LINE_AA, SHIFT)


def circle(img: np.ndarray, x: float, y: float, r: float, color: Color) -> None:
    """Fill a disc."""
    cv2.circle(img, pt(x, y), max(1, round(r * _ONE)), color, -1, cv2.LINE_AA, SHIFT)


def ellipse(
    img: np.ndarray, x: float, y: float, rx: float, ry: float, color: Color, angle: float = 0.0
) -> None:
    cv2.ellipse(
        img,
        pt(x, y),
        (max(1, round(rx * _ONE)), max(1, round(ry * _ONE))),
        angle,
        0,
        360,
        color,
        -1,
        cv2.LINE_AA,
        SHIFT,
    )


def text(
    img: np.ndarray,
    text: str,
    cx: float,
    cy: float,
    width: float,
    color: Color,
    thick_frac: float = 0.12,
) -> None:
    """Centred text scaled to ``width`` pixels (skipped when too small to read)."""
    if width < 6:
        return
    font = cv2.FONT_HERSHEY_SIMPLEX
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, 2)
    scale = width / max(tw, 1)
    thick = max(1, round(th * scale * thick_frac * 1.5))
    (tw2, th2), _ = cv2.getTextSize(text, font, scale, thick)
    cv2.putText(
        img,
        text,
        (round(cx - tw2 / 2), round(cy + th2 / 2)),
        font,
        scale,
        color,
        thick,
        cv2.LINE_AA,
    )


def octagon(img: np.ndarray, cx: float, cy: float, r: float, color: Color) -> None:
    pts = [
        (cx + r * np.cos(np.pi / 8 + k * np.pi / 4), cy + r * np.sin(np.pi / 8 + k * np.pi / 4))
        for k in range(8)
    ]
    poly(img, pts, color)


__all__ = ["SHIFT", "Color", "circle", "ellipse", "octagon", "poly", "pt", "rect", "scale", "text"]
