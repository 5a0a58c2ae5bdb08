"""rerun recordings: written with the real SDK, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import rerun as rr
from outputs_data import Scan, make_scan

from logscan.errors import OutputError
from logscan.outputs.rerun import RecordingWriter

CAM = "camera/camera_front_image_compressed"


@pytest.fixture
def scan() -> Scan:
    return make_scan()


def _write(scan: Scan, path: Path, recording_id: str = "rec-1") -> None:
    with RecordingWriter(path, log_name=scan.frames[0].log, recording_id=recording_id) as w:
        for f, d, r in zip(scan.frames, scan.descriptions, scan.results, strict=True):
            w.add_frame(f, d, r.verdict)
        w.finish(scan.results, scan.intervals)


def _rows(path: Path) -> Counter[str]:
    """Non-static rows per entity path."""
    counts: Counter[str] = Counter()
    for chunk in rr.chunk.RrdReader(path).stream():
        if not chunk.is_static:
            counts[chunk.entity_path] += chunk.num_rows
    return counts


def test_recording_holds_frames_scores_and_intervals(scan: Scan, tmp_path: Path) -> None:
    path = tmp_path / "rec" / "a.rrd"
    _write(scan, path)
    rows = _rows(path)
    n = len(scan.frames)
    assert rows[f"/{CAM}/image"] == n
    assert rows[f"/{CAM}/boxes"] == n
    assert rows["/text/camera_front_image_compressed/description"] == n
    assert rows["/text/camera_front_image_compressed/llm"] == n
    for d in ("knn", "mahalanobis", "llm"):
        assert rows[f"/scores/camera_front_image_compressed/{d}/score"] == n
        assert rows[f"/scores/camera_front_image_compressed/{d}/threshold"] == n
        assert rows[f"/flags/camera_front_image_compressed/{d}"] == n
    assert rows["/flags/camera_front_image_compressed/fused"] == n
    assert rows["/flags/camera_front_image_compressed/interval"] == n
    assert rows["/events"] == len(scan.intervals) == 2
    reader = rr.chunk.RrdReader(path)
    (store,) = reader.recordings()
    assert store.recording_id == "rec-1" and store.application_id == "logscan"
    (blueprint,) = reader.blueprints()
    views = []
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kind = batch.column(batch.schema.names.index("ViewBlueprint:class_identifier"))
            origin = batch.column(batch.schema.names.index("ViewBlueprint:space_origin"))
            views += [
                (k[0], o[0]) for k, o in zip(kind.to_pylist(), origin.to_pylist(), strict=True)
            ]
    t = "camera_front_image_compressed"
    assert sorted(views) == sorted(
        [("2D", CAM), ("TextLog", "events"), ("TimeSeries", f"flags/{t}"),
         ("TextDocument", f"text/{t}/description"), ("TextDocument", f"text/{t}/llm"),
         ("TextLog", f"text/{t}/reasons")]
        + [("TimeSeries", f"scores/{t}/{d}") for d in ("knn", "mahalanobis", "llm")]
    )  # fmt: skip
    summary = reader.store().summary()
    assert "ros_time" in summary


def test_recording_images_are_the_original_jpeg_bytes(scan: Scan, tmp_path: Path) -> None:
    path = tmp_path / "a.rrd"
    _write(scan, path)
    blobs = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path == f"/{CAM}/image":
            batch = chunk.to_record_batch()
            for cell in batch.column(batch.schema.names.index("EncodedImage:blob")).to_pylist():
                blobs.append(bytes(cell[0]))
    assert len(blobs) == len(scan.frames)
    assert set(blobs) == {f.encoded for f in scan.frames}


def test_recording_encodes_raw_frames(tmp_path: Path) -> None:
    scan = make_scan(encoded=False, n=4, anomalous=())
    path = tmp_path / "raw.rrd"
    _write(scan, path)
    assert _rows(path)[f"/{CAM}/image"] == 4
    assert scan.intervals == []


def test_recording_ids_are_kept_distinct(scan: Scan, tmp_path: Path) -> None:
    _write(scan, tmp_path / "a.rrd", "id-a")
    _write(scan, tmp_path / "b.rrd", "id-b")
    ids = {
        rr.chunk.RrdReader(p).recordings()[0].recording_id
        for p in (tmp_path / "a.rrd", tmp_path / "b.rrd")
    }
    assert ids == {"id-a", "id-b"}


def test_recording_failure_leaves_no_file_and_keeps_old(scan: Scan, tmp_path: Path) -> None:
    path = tmp_path / "a.rrd"
    _write(scan, path, "old")
    before = path.read_bytes()
    with pytest.raises(RuntimeError), RecordingWriter(path, log_name="x", recording_id="new") as w:
        w.add_frame(scan.frames[0], scan.descriptions[0], None)
        raise RuntimeError("scan died")
    assert path.read_bytes() == before
    # leaving without finish() is not a commit either
    with RecordingWriter(path, log_name="x", recording_id="new2") as w:
        w.add_frame(scan.frames[0], scan.descriptions[0], None)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.rrd"]


def test_recording_finish_rejects_results_of_another_log(scan: Scan, tmp_path: Path) -> None:
    with (
        pytest.raises(OutputError, match=r"belong to log 'other\.bag'"),
        RecordingWriter(tmp_path / "a.rrd", log_name="other.bag", recording_id="r") as w,
    ):
        w.finish(scan.results, scan.intervals)
    assert not (tmp_path / "a.rrd").exists()


def test_recording_add_after_finish_raises(scan: Scan, tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "a.rrd", log_name=scan.frames[0].log, recording_id="r") as w:
        w.finish([], [])
        with pytest.raises(OutputError, match="not open"):
            w.add_frame(scan.frames[0], None, None)
    assert _rows(tmp_path / "a.rrd")[f"/{CAM}/image"] == 0


@pytest.mark.skipif(shutil.which("rerun") is None and not Path(sys.executable).with_name("rerun").exists(),
                    reason="the rerun CLI is not installed")  # fmt: skip
def test_recording_verifies_with_rerun_cli(scan: Scan, tmp_path: Path) -> None:
    path = tmp_path / "a.rrd"
    _write(scan, path)
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    proc = subprocess.run(
        [exe, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60,
        env={"CI": "1", "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr


def test_recording_takes_late_verdicts_from_results(scan: Scan, tmp_path: Path) -> None:
    """The pipeline streams frames before the LLM has judged them: finish() logs the verdicts."""
    path = tmp_path / "late.rrd"
    with RecordingWriter(path, log_name=scan.frames[0].log, recording_id="late") as w:
        for i, (f, d) in enumerate(zip(scan.frames, scan.descriptions, strict=True)):
            w.add_frame(f, d, scan.results[i].verdict if i < 3 else None)
        w.finish(scan.results, scan.intervals)
    assert _rows(path)["/text/camera_front_image_compressed/llm"] == len(scan.frames)
    texts = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path == "/text/camera_front_image_compressed/llm":
            batch = chunk.to_record_batch()
            texts += [
                c[0]
                for c in batch.column(batch.schema.names.index("TextDocument:text")).to_pylist()
            ]
    assert sum("verdict: anomaly" in t for t in texts) == 5
    assert any("a stop sign on a billboard is not a traffic control" in t for t in texts)


def test_default_blueprint_without_topics_saves(tmp_path: Path) -> None:
    from logscan.outputs.blueprint import default_blueprint

    bp = default_blueprint()
    assert bp.root_container is not None
    bp.save("logscan", str(tmp_path / "view.rbl"))
    (store,) = rr.chunk.RrdReader(tmp_path / "view.rbl").blueprints()
    origins = set()
    for chunk in rr.chunk.RrdReader(tmp_path / "view.rbl").stream(store=store):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            col = batch.column(batch.schema.names.index("ViewBlueprint:space_origin"))
            origins |= {o[0] for o in col.to_pylist()}
    assert origins == {"camera", "scores", "flags", "text", "events"}


def test_recording_marks_unobserved_frames_grey(scan: Scan, tmp_path: Path) -> None:
    import dataclasses

    from logscan.records import SceneDescription

    unseen = {2, 3, 4}
    descs = [
        SceneDescription((), "annotations", state="unmatched", topic="/perception/objects")
        if i in unseen
        else d
        for i, d in enumerate(scan.descriptions)
    ]
    results = [
        dataclasses.replace(r, description=descs[i], verdict=None, fused_flag=None)
        if i in unseen
        else r
        for i, r in enumerate(scan.results)
    ]
    path = tmp_path / "u.rrd"
    with RecordingWriter(path, log_name=scan.frames[0].log, recording_id="u") as w:
        for f, d, r in zip(scan.frames, descs, results, strict=True):
            w.add_frame(f, d, r.verdict)
        w.finish(results, scan.intervals)
    rows = _rows(path)
    t = "camera_front_image_compressed"
    n = len(scan.frames)
    assert rows[f"/flags/{t}/fused"] == n - len(unseen)  # no fused value where nothing observed
    assert rows[f"/flags/{t}/unobserved"] == len(unseen)
    assert rows[f"/{CAM}/boxes"] == n  # the grey "unobserved" box over the whole image
    texts = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path == f"/text/{t}/description":
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith("TextDocument:text"):
                    texts += [
                        v[0] for v in batch.column(batch.schema.names.index(name)).to_pylist()
                    ]
    assert sum("UNOBSERVED" in x for x in texts) == len(unseen), texts


def test_a_video_camera_is_carried_as_its_own_h264_stream(tmp_path: Path) -> None:
    """A video camera's recording holds its logged packets as a VideoStream (codec H.264,
    every packet at full rate, keyframes marked, no re-encoding) and no 2 Hz stills."""
    from videofiles import VCAM, encode, write_video_log

    from logscan.logs import open_log, sample_frames
    from logscan.outputs.sinks import RecordingSink

    stream = encode(60, gop=15)
    times = [1_700_000_000_000_000_000 + round(k * 1e9 / 30) for k in range(60)]
    log = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    sink = RecordingSink(tmp_path / "run")
    with open_log(log) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0))
    for f in frames:
        sink.on_frame("drive/v.mcap", f, _described())
    sink.on_log_done("drive/v.mcap", [], [])
    assert sink.notes == []
    path = tmp_path / "run" / sink.recordings["drive/v.mcap"]
    entity = "/camera/camera_front_video/video"
    samples, keys, stamps, codecs = [], [], [], []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if "VideoStream:codec" in cols:
            codecs += batch.column(cols.index("VideoStream:codec")).to_pylist()
        if "VideoStream:sample" in cols:
            samples += [bytes(c[0]) for c in batch.column(cols.index("VideoStream:sample")).to_pylist()]  # fmt: skip
            keys += [c[0] for c in batch.column(cols.index("VideoStream:is_keyframe")).to_pylist()]
            stamps += [t.value for t in batch.column(cols.index("ros_time")).to_pylist()]
    assert samples == [p for p, _ in stream]  # the logged bytes, every one of them
    assert keys == [k for _, k in stream] and stamps == times
    assert [c[0] for c in codecs] == [rr.VideoCodec.H264.value]
    rows = _rows(path)
    assert rows["/camera/camera_front_video/image"] == 0  # the video carries the picture
    assert rows["/camera/camera_front_video/boxes"] == len(frames)


def _described():  # type: ignore[no-untyped-def]
    from logscan.records import SceneDescription, SceneObject

    return SceneDescription((SceneObject("car", box=(1.0, 1.0, 9.0, 9.0)),), "annotations", state="described")  # fmt: skip


def test_a_codec_rerun_cannot_carry_falls_back_to_the_sampled_frames(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from videofiles import VCAM, encode, write_video_log

    import logscan.outputs.rerun as rerun_mod
    from logscan.logs import open_log, sample_frames
    from logscan.outputs.sinks import RecordingSink

    monkeypatch.setattr(rerun_mod, "_VIDEO_CODECS", {})  # as if rerun had no H.264
    stream = encode(30, gop=15)
    times = [1_700_000_000_000_000_000 + round(k * 1e9 / 30) for k in range(30)]
    log = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    with open_log(log) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0))
    sink = RecordingSink(tmp_path / "run")
    for f in frames:
        sink.on_frame("v.mcap", f, _described())
    sink.on_log_done("v.mcap", [], [])
    assert len(sink.notes) == 1 and "rerun cannot carry h264" in sink.notes[0]
    rows = _rows(tmp_path / "run" / sink.recordings["v.mcap"])
    assert rows["/camera/camera_front_video/image"] == len(frames)
    assert rows["/camera/camera_front_video/video"] == 0
