"""The box a reason names is highlighted: drawn on the report's thumbnail and logged as its own
magenta box entity in the rerun recording (issue 18)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import rerun as rr

from logscan.outputs.rerun import RecordingWriter
from logscan.outputs.sinks import ThumbnailSink
from logscan.outputs.thumbs import REASON_RGB
from logscan.records import DetectorScore, Frame, FrameResult, Reason, SceneDescription, SceneObject

LOG, TOPIC = "drive/a.mcap", "/cam"


def _frame(i: int, w: int = 640, h: int = 320) -> Frame:
    img = np.full((h, w, 3), 90, np.uint8)
    return Frame(LOG, TOPIC, 1_000_000_000 * (i + 1), img, hashlib.sha256(bytes([i])).hexdigest())


def _desc() -> SceneDescription:
    return SceneDescription(
        (SceneObject("elephant", "on the road", (200.0, 100.0, 400.0, 260.0)),), "t"
    )


def _result(frame: Frame, reasons: tuple[Reason, ...]) -> FrameResult:
    return FrameResult(
        LOG, TOPIC, frame.t_ns, frame.digest, _desc(),
        (DetectorScore("embedding", 0.4, 0.1, bool(reasons)),), fused_flag=bool(reasons),
        reasons=reasons,
    )  # fmt: skip


BOXED = Reason("embedding", '"elephant on the road" — 0.4', 0.4, 0.1,
               phrase="elephant on the road", box=(200.0, 100.0, 400.0, 260.0))  # fmt: skip
PLAIN = Reason("mahalanobis", "mahalanobis: 1.2x the threshold", 60.0, 50.0)


def _magenta(px: np.ndarray) -> bool:
    r, g, b = (int(v) for v in px)
    return r > 180 and b > 180 and g < 90


def test_thumbnail_of_a_flagged_frame_shows_the_reasons_box_scaled_to_the_thumbnail(
    tmp_path: Path,
) -> None:
    sink = ThumbnailSink(tmp_path)
    frames = [_frame(0), _frame(1), _frame(2)]
    for f in frames:
        sink.on_frame(LOG, f, _desc())
    results = [
        _result(frames[0], (BOXED, PLAIN)),
        _result(frames[1], (PLAIN,)),
        _result(frames[2], ()),
    ]
    sink.on_log_done(LOG, results, [])
    rels = sink.column(results)
    imgs = [cv2.cvtColor(cv2.imread(str(tmp_path / p)), cv2.COLOR_BGR2RGB) for p in rels]
    assert imgs[0].shape[1] == 320  # 640-wide frame, 320-wide thumbnail: the box is halved
    # the outline runs along x0 = 100, from y0 = 50 to y1 = 130, in magenta
    assert all(_magenta(imgs[0][y, 100]) for y in range(60, 125, 8))
    assert all(_magenta(imgs[0][y, 200]) for y in range(60, 125, 8))
    assert not _magenta(imgs[0][90, 150])  # inside the box: the frame, not paint
    assert not _magenta(imgs[0][20, 20])
    # no box named (a score reason, or no reason at all): the thumbnail is the plain frame
    for img in imgs[1:]:
        assert not any(_magenta(px) for px in img.reshape(-1, 3)[::97])
    assert REASON_RGB == (255, 0, 255)


def test_recording_logs_the_reasons_box_and_why_text_at_flagged_frames(tmp_path: Path) -> None:
    path = tmp_path / "a.rrd"
    frames = [_frame(i) for i in range(4)]
    reasons = [(BOXED,), (), (PLAIN,), ()]
    results = [_result(f, r) for f, r in zip(frames, reasons, strict=True)]
    with RecordingWriter(path, log_name=LOG, recording_id="r1") as w:
        for f in frames:
            w.add_frame(f, _desc(), None)
        w.finish(results, [])
    rows: dict[str, int] = {}
    texts: list[str] = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        if chunk.entity_path == "/text/cam/reasons":
            batch = chunk.to_record_batch()
            col = next(n for n in batch.schema.names if n.endswith("TextLog:text"))
            texts += [v[0] for v in batch.column(col).to_pylist()]
    # a box at frame 0, cleared at frame 1 (no box there), nothing more
    assert rows["/camera/cam/reason_boxes"] == 2
    assert rows["/text/cam/reasons"] == 2
    assert texts == [f"embedding: {BOXED.text}", f"mahalanobis: {PLAIN.text}"]


def test_recordings_blueprint_opens_on_the_first_flagged_interval(tmp_path: Path) -> None:
    from logscan.records import Interval

    path = tmp_path / "b.rrd"
    frames = [_frame(i) for i in range(6)]
    results = [_result(f, (BOXED,) if i in (1, 2, 4) else ()) for i, f in enumerate(frames)]
    ivs = [
        Interval(
            1, LOG, TOPIC, frames[4].t_ns, frames[4].t_ns, 1, ("embedding",), frames[4].t_ns, 4.0
        ),
        Interval(
            0, LOG, TOPIC, frames[1].t_ns, frames[2].t_ns, 2, ("embedding",), frames[1].t_ns, 4.0
        ),
    ]
    with RecordingWriter(path, log_name=LOG, recording_id="r2") as w:
        for f in frames:
            w.add_frame(f, _desc(), None)
        w.finish(results, ivs)
    reader = rr.chunk.RrdReader(path)
    (blueprint,) = reader.blueprints()
    selections = []
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "TimePanelBlueprint:time_selection" in batch.schema.names:
            col = batch.column(batch.schema.names.index("TimePanelBlueprint:time_selection"))
            selections += [v[0] for v in col.to_pylist()]
    assert selections == [{"min": frames[1].t_ns, "max": frames[2].t_ns}]
