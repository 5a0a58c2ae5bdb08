"""Small JPEG thumbnails of sampled frames for the HTML report.

Names are deterministic in (log, topic, t_ns), so a rescan overwrites the same
files instead of piling up new ones, and the results table can refer to them by
a stable relative path.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from logscan._io import atomic_write_bytes
from logscan.errors import OutputError
from logscan.outputs._names import slug
from logscan.records import Box, Frame

THUMBS_DIR = "thumbs"
JPEG_QUALITY = 85


def thumbnail_relpath(log: str, topic: str, t_ns: int) -> str:
    """The POSIX path, relative to the run directory, of a frame's thumbnail."""
    return f"{THUMBS_DIR}/{slug(log, topic)}/{int(t_ns)}.jpg"


def encode_jpeg(
    image: np.ndarray, *, width: int | None = None, quality: int = JPEG_QUALITY
) -> bytes:
    """JPEG bytes of an RGB uint8 image, downscaled to ``width`` if it is wider."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise OutputError(
            f"cannot encode image of dtype {image.dtype} and shape {image.shape}: expected uint8 (H, W, 3)"
        )
    h, w = image.shape[:2]
    if width is not None and w > width:
        height = max(1, round(h * width / w))
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise OutputError(f"cv2.imencode failed for an image of shape {image.shape}")
    return buf.tobytes()


def write_thumbnail(
    run_dir: Path,
    frame: Frame,
    *,
    width: int = 320,
    write: Callable[[Path, bytes], None] = atomic_write_bytes,
) -> str:
    """Write a ``width``-pixel-wide JPEG of ``frame`` under ``run_dir/thumbs/``; return its
    relative path. ``write`` stores the bytes (atomically: :func:`~logscan._io.atomic_write_bytes`
    here, or a :class:`~logscan._io.BackgroundWriter`'s ``write``)."""
    rel = thumbnail_relpath(frame.log, frame.topic, frame.t_ns)
    write(Path(run_dir) / rel, encode_jpeg(frame.image, width=width))
    return rel


#: The colour (RGB) of a box a reason names: the same magenta as in the recordings.
REASON_RGB = (255, 0, 255)


#: A heat map shows where it is at least this share of its largest value.
HEAT_FLOOR = 0.35
#: The heat colour's opacity at the largest value (it fades to 0 at the floor).
HEAT_ALPHA = 0.6


def heat_layer(heat: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """A reason's heat map (coarse uint8 grid, 255 = largest) at ``width`` x ``height``: its
    colours (RGB uint8, the "jet" colour map: blue to red at the peak) and opacity (float32
    in [0, HEAT_ALPHA], 0 below ``HEAT_FLOOR`` of the largest value)."""
    grid = np.asarray(heat, dtype=np.uint8)
    big = cv2.resize(grid, (int(width), int(height)), interpolation=cv2.INTER_LINEAR)
    rgb = cv2.cvtColor(cv2.applyColorMap(big, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
    level = big.astype(np.float32) / 255.0
    alpha = np.clip((level - HEAT_FLOOR) / (1.0 - HEAT_FLOOR), 0.0, 1.0) * HEAT_ALPHA
    return rgb, alpha.astype(np.float32)


def highlight_thumbnail(
    run_dir: Path,
    rel: str,
    boxes: Sequence[tuple[Box, str]],
    frame_width: int,
    heatmaps: Sequence[np.ndarray] = (),
) -> None:
    """Draw ``heatmaps`` (reasons' coarse grids over the whole frame, see :func:`heat_layer`)
    and then ``boxes`` (frame pixels, each with a short label) onto the thumbnail at ``rel``.

    The thumbnail is rewritten in place (atomically); boxes are scaled to its width.
    """
    path = Path(run_dir) / rel
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OutputError(f"{str(path)!r}: cannot read the thumbnail to highlight")
    for heat in heatmaps:
        rgb, alpha = heat_layer(heat, bgr.shape[1], bgr.shape[0])
        a = alpha[..., None]
        bgr = np.rint(bgr * (1.0 - a) + rgb[..., ::-1] * a).astype(np.uint8)
    k = bgr.shape[1] / max(1, int(frame_width))
    colour = REASON_RGB[::-1]
    for box, label in boxes:
        x0, y0, x1, y1 = (round(v * k) for v in box)
        cv2.rectangle(bgr, (x0, y0), (x1, y1), colour, 2)
        if label:
            text = label[:40]
            (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
            ty = y0 - 3 if y0 - th - 4 >= 0 else min(bgr.shape[0] - 2, y1 + th + 3)
            cv2.rectangle(bgr, (x0, ty - th - 2), (x0 + tw + 2, ty + 2), colour, -1)
            cv2.putText(bgr, text, (x0 + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise OutputError(f"{str(path)!r}: cannot encode the highlighted thumbnail")
    atomic_write_bytes(path, buf.tobytes())


__all__ = [
    "HEAT_ALPHA",
    "HEAT_FLOOR",
    "REASON_RGB",
    "THUMBS_DIR",
    "encode_jpeg",
    "heat_layer",
    "highlight_thumbnail",
    "thumbnail_relpath",
    "write_thumbnail",
]
