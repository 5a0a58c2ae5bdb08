"""The autoencoder's reconstruction-error heat map reaches the reviewer: drawn over the report's
thumbnail and logged over the frame in the rerun recording (issue 18)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr

from logscan.detectors.autoencoder import coarse_heatmap
from logscan.outputs.rerun import RecordingWriter
from logscan.outputs.sinks import ThumbnailSink
from logscan.outputs.tables import reasons_from_json, reasons_json
from logscan.outputs.thumbs import HEAT_ALPHA, heat_layer
from logscan.records import DetectorScore, Frame, FrameResult, Reason

LOG, TOPIC = "manip/a.mcap", "/cam"
W, H = 640, 480


def _frame(i: int) -> Frame:
    img = np.full((H, W, 3), 120, np.uint8)
    return Frame(LOG, TOPIC, 1_000_000_000 * (i + 1), img, hashlib.sha256(bytes([i])).hexdigest())


def _error_map() -> np.ndarray:
    """A frame-sized error map, hot at x 400-480, y 120-200 (a region of 80 x 80 pixels)."""
    err = np.full((H, W), 0.01, np.float32)
    err[120:200, 400:480] = 0.5
    return err


HOT = Reason("autoencoder", "reconstruction error 3.1x the threshold", 0.031, 0.01,
             box=(400.0, 120.0, 480.0, 240.0), heatmap=coarse_heatmap(_error_map()))  # fmt: skip


def _result(frame: Frame, reasons: tuple[Reason, ...]) -> FrameResult:
    return FrameResult(
        LOG, TOPIC, frame.t_ns, frame.digest, None,
        (DetectorScore("autoencoder", 0.031 if reasons else 0.001, 0.01, bool(reasons)),),
        fused_flag=bool(reasons), reasons=reasons,
    )  # fmt: skip


def test_coarse_heatmap_keeps_the_frames_aspect_and_puts_255_at_the_hot_region() -> None:
    grid = HOT.heatmap
    assert grid is not None and grid.dtype == np.uint8 and grid.shape == (24, 32)
    ys, xs = np.nonzero(grid == 255)
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (6, 9, 20, 23)  # 120-200 / 20, 400-480 / 20
    assert grid[0, 0] < 20  # the cold rest of the frame
    assert not coarse_heatmap(np.zeros((H, W))).any()
    assert coarse_heatmap(np.full((4, 6), np.nan)).shape == (4, 6)


def test_a_reasons_heat_map_round_trips_through_the_results_table_json() -> None:
    (back,) = reasons_from_json(reasons_json((HOT,)))
    assert back == HOT and back.heatmap is not None
    assert back.heatmap.tobytes() == HOT.heatmap.tobytes()
    with pytest.raises(ValueError, match="not 2x2"):
        Reason.from_json({**HOT.to_json(), "heatmap": {"h": 2, "w": 2, "u8": "AAA="}})


def test_heat_layer_is_transparent_below_the_floor_and_opaque_at_the_peak() -> None:
    rgb, alpha = heat_layer(HOT.heatmap, W, H)
    assert rgb.shape == (H, W, 3) and alpha.shape == (H, W)
    assert alpha[160, 440] == pytest.approx(HEAT_ALPHA, abs=0.02)
    assert alpha[20, 20] == 0.0 and alpha[400, 100] == 0.0


def test_thumbnail_of_an_autoencoder_flag_shows_the_heat_over_the_hot_region_only(
    tmp_path: Path,
) -> None:
    sink = ThumbnailSink(tmp_path)
    frames = [_frame(0), _frame(1)]
    for f in frames:
        sink.on_frame(LOG, f, None)  # type: ignore[arg-type]
    results = [_result(frames[0], (HOT,)), _result(frames[1], ())]
    sink.on_log_done(LOG, results, [])
    hot, plain = (cv2.imread(str(tmp_path / p)).astype(int) for p in sink.column(results))
    assert hot.shape[:2] == (240, 320)  # thumbnails are 320 wide: the region is at half scale
    diff = np.abs(hot - plain).sum(axis=2)
    assert diff[80, 220] > 60  # the middle of the hot region is coloured
    assert diff[20:40, 20:120].max() < 25  # far from it, the frame as it was (JPEG noise only)
    assert diff[180:230, 0:150].max() < 25


def test_recording_logs_the_heat_image_scaled_onto_the_frame_in_its_own_view(
    tmp_path: Path,
) -> None:
    path = tmp_path / "a.rrd"
    frames = [_frame(i) for i in range(3)]
    results = [_result(f, (HOT,) if i == 0 else ()) for i, f in enumerate(frames)]
    with RecordingWriter(path, log_name=LOG, recording_id="h1") as w:
        for f in frames:
            w.add_frame(f, None, None)
        w.finish(results, [])
    images, scales, rows = [], [], 0
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.is_static or chunk.entity_path != "/heat/cam":
            continue
        rows += chunk.num_rows
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("Image:format"):
                images += batch.column(name).to_pylist()
            if name.endswith("Transform3D:scale"):
                scales += batch.column(name).to_pylist()
    assert rows == 3  # the transform and the image at frame 0, the clear at frame 1
    assert images and images[0][0]["width"] == 32 and images[0][0]["height"] == 24
    assert scales == [[[W / 32, H / 24, 1.0]]]
    (blueprint,) = rr.chunk.RrdReader(path).blueprints()
    origins = []
    for chunk in rr.chunk.RrdReader(path).stream(store=blueprint):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("SpaceViewOrigin") or name.endswith(":space_origin"):
                origins += [v[0] for v in batch.column(name).to_pylist() if v]
    assert "heat/cam" in origins and "camera/cam" in origins, origins


def test_an_intervals_reasons_keep_the_text_and_leave_the_heat_maps_to_its_frames() -> None:
    from logscan.intervals import build_intervals

    frames = [_frame(i) for i in range(3)]
    results, (iv,) = build_intervals([_result(f, (HOT,)) for f in frames])
    assert all(r.reasons[0].heatmap is not None for r in results)
    assert iv.reasons == (HOT,) and iv.reasons[0].heatmap is None
