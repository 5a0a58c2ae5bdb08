"""Thumbnails: deterministic names, downscaled JPEGs that decode back."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from outputs_data import Scan, make_scan

from logscan.errors import OutputError
from logscan.outputs.thumbs import encode_jpeg, thumbnail_relpath, write_thumbnail


@pytest.fixture
def scan() -> Scan:
    return make_scan()


def _read(path: Path) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None, path
    return np.asarray(img)


def test_write_thumbnail_downscales_and_names_deterministically(scan: Scan, tmp_path: Path) -> None:
    frame = scan.frames[3]
    rel = write_thumbnail(tmp_path, frame, width=64)
    assert rel == thumbnail_relpath(frame.log, frame.topic, frame.t_ns)
    assert rel.startswith("thumbs/") and rel.endswith(f"/{frame.t_ns}.jpg")
    img = _read(tmp_path / rel)
    assert img.shape == (48, 64, 3)  # 96x128 halved, aspect kept
    # colours survive (RGB in, BGR on disk): red ramps left to right, blue = 3 * 23, no green
    rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(int)
    assert np.abs(rgb[24, 60] - [240, 0, 69]).max() < 25
    assert np.abs(rgb[24, 2] - [6, 0, 69]).max() < 25
    assert write_thumbnail(tmp_path, frame, width=64) == rel  # same name again


def test_write_thumbnail_never_upscales(scan: Scan, tmp_path: Path) -> None:
    rel = write_thumbnail(tmp_path, scan.frames[0], width=1000)
    img = _read(tmp_path / rel)
    assert img.shape[:2] == (96, 128)


def test_thumbnail_relpath_separates_logs_and_topics() -> None:
    names = {
        thumbnail_relpath("a/b.mcap", "/cam", 1),
        thumbnail_relpath("a_b.mcap", "/cam", 1),
        thumbnail_relpath("a/b.mcap", "/cam2", 1),
        thumbnail_relpath("a/b.mcap", "/cam", 2),
    }
    assert len(names) == 4
    assert all(".." not in n and " " not in n for n in names)


def test_encode_jpeg_rejects_non_rgb() -> None:
    with pytest.raises(OutputError, match="expected uint8"):
        encode_jpeg(np.zeros((4, 4), np.uint8))
