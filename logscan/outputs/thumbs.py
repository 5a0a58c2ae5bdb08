"""Small JPEG thumbnails of sampled frames for the HTML report.

Names are deterministic in (log, topic, t_ns), so a rescan overwrites the same
files instead of piling up new ones, and the results table can refer to them by
a stable relative path.
"""

from __future__ import annotations

from collections.abc import Sequence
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


def write_thumbnail(run_dir: Path, frame: Frame, *, width: int = 320) -> str:
    """Write a ``width``-pixel-wide JPEG of ``frame`` under ``run_dir/thumbs/``; return its relative path."""
    rel = thumbnail_relpath(frame.log, frame.topic, frame.t_ns)
    atomic_write_bytes(Path(run_dir) / rel, encode_jpeg(frame.image, width=width))
    return rel


#: The colour (RGB) of a box a reason names: the same magenta as in the recordings.
REASON_RGB = (255, 0, 255)


def highlight_thumbnail(
    run_dir: Path,
    rel: str,
    boxes: Sequence[tuple[Box, str]],
    frame_width: int,
) -> None:
    """Draw ``boxes`` (frame pixels, each with a short label) onto the thumbnail at ``rel``.

    The thumbnail is rewritten in place (atomically); boxes are scaled to its width.
    """
    path = Path(run_dir) / rel
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OutputError(f"{str(path)!r}: cannot read the thumbnail to highlight")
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
    "REASON_RGB",
    "THUMBS_DIR",
    "encode_jpeg",
    "highlight_thumbnail",
    "thumbnail_relpath",
    "write_thumbnail",
]
