"""Generate the sample logs, their ground truth and a contact sheet.

:func:`generate_samples` renders each :class:`~logscan_samplegen.scenarios.LogSpec`
frame by frame, derives perception and ground truth from the same projected
boxes the drawing used, and writes the log with :func:`writers.write_log`.
Ground-truth anomaly intervals are runs of camera-frame times at which the
anomaly is perceivable: ``[first_t_ns, last_t_ns]`` inclusive, camera log time.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from logscan._io import atomic_write_bytes, atomic_write_text
from logscan_samplegen.contact import write_contact_sheet
from logscan_samplegen.drive_world import DriveWorld
from logscan_samplegen.perception import exact_perception, noisy_perception
from logscan_samplegen.render_drive import render_frame
from logscan_samplegen.render_manip import ManipEpisode, render_manip
from logscan_samplegen.results import LogResult, SampleSet
from logscan_samplegen.scenarios import SAMPLE_SET, LogSpec
from logscan_samplegen.video import as_video
from logscan_samplegen.writers import Rec, SampleWriteError, write_log

JPEG_QUALITY = 72
CAMERA_FRONT = "/camera/front/image/compressed"
CAMERA_FRONT_RAW = "/camera/front/image_raw"
CAMERA_TOP = "/camera/top/image/compressed"
#: The cameras of the logs whose camera is H.264 video (``LogSpec.camera == "h264"``).
CAMERA_FRONT_VIDEO = "/camera/front/video"
CAMERA_TOP_VIDEO = "/camera/top/video"
ANNOTATIONS = "/perception/annotations"
#: Perception messages are logged this long after the frame they describe.
PERCEPTION_LATENCY_NS = 30_000_000
#: ``lagged`` JSON perception arrives this long after its frame (long-tailed, seeded per log).
LAGGED_LATENCY_NS = (30_000_000, 160_000_000)
#: The camera's short name in ``lagged`` JSON perception (a segment of its topic).
CAMERA_SHORT_NAME = "front"
SPEED_RATE_HZ = 20.0
#: Box height (px) at which the contact sheet shows each anomaly (and, by default, a sign or light).
_PREVIEW_PX = {
    "stop_sign_billboard": 28.0,
    "stop_sign_poster": 40.0,
    "traffic_light_truck": 40.0,
    "strange_object": 50.0,
}


def _jpeg(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    )
    if not ok:
        raise SampleWriteError("cv2.imencode failed to encode a sample frame as JPEG")
    return bytes(buf)


def _intervals(stamps: Sequence[int], flags: Sequence[bool]) -> list[list[int]]:
    """Runs of flagged frame times as ``[first, last]`` inclusive."""
    out: list[list[int]] = []
    start: int | None = None
    prev = 0
    for t, f in zip(stamps, flags, strict=True):
        if f and start is None:
            start = t
        if not f and start is not None:
            out.append([start, prev])
            start = None
        prev = t
    if start is not None:
        out.append([start, prev])
    return out


def _frame_stamps(spec: LogSpec, rng: np.random.Generator) -> list[int]:
    """Camera stamps: nominal period plus up to 2 ms of seeded jitter."""
    period = round(1e9 / spec.rate_hz)
    n = int(spec.duration_s * spec.rate_hz)
    jitter = rng.integers(0, 2_000_000, size=n)
    return [spec.start_ns + k * period + int(jitter[k]) for k in range(n)]


def _lagged_latency(rng: np.random.Generator) -> int:
    """Inference latency with a long tail: 30 ms at best, median ~60 ms, up to 160 ms."""
    lo, hi = LAGGED_LATENCY_NS
    return lo + int((hi - lo) * float(rng.random()) ** 2)


def generate_drive(spec: LogSpec) -> tuple[list[Rec], dict[str, Any], np.ndarray, int]:
    """Records, ground-truth entry, preview frame and in-view frame count of one drive."""
    world = DriveWorld(spec)
    noise_rng = np.random.default_rng(spec.seed + 1)
    stamps = _frame_stamps(spec, np.random.default_rng(spec.seed + 2))
    raw = spec.camera == "raw"
    video = spec.camera == "h264"
    cam_topic = CAMERA_FRONT_RAW if raw else CAMERA_FRONT_VIDEO if video else CAMERA_FRONT
    per_topic = (
        "/perception/detections" if spec.perception == "detections" else "/perception/objects"
    )
    noisy_topic = per_topic.replace("/perception/", "/perception/noisy/")
    lagged = spec.perception_style == "lagged"
    lag_rng = np.random.default_rng(spec.seed + 3)  # its own stream: other draws unchanged
    tracks: dict[int, str] = {}
    last_published = 0
    recs: list[Rec] = []
    flags: list[bool] = []
    kinds: set[str] = set()
    best: tuple[float, np.ndarray] | None = None
    for stamp in stamps:
        t = (stamp - spec.start_ns) / 1e9
        img, seen = render_frame(world, t)
        exact = exact_perception(seen, tracks)
        noisy = noisy_perception(exact, noise_rng)
        lag = _lagged_latency(lag_rng) if lagged else PERCEPTION_LATENCY_NS
        # one sequential pipeline: a result is never published before the previous one
        published = max(stamp + lag, last_published + 1_000_000)
        last_published = published
        anomalies = [d for d in exact if d.anomaly]
        in_view = bool(anomalies)
        flags.append(in_view)
        kind = anomalies[0].anomaly if anomalies else None
        if kind:
            kinds.add(kind)
        recs.append(
            Rec(
                cam_topic,
                "raw" if raw else "h264" if video else "jpeg",
                stamp,
                img if raw or video else _jpeg(img),
                stamp,
                "camera_front",
            )
        )
        for topic, dets in ((per_topic, exact), (noisy_topic, noisy)):
            if spec.perception == "detections":
                recs.append(
                    Rec(
                        topic,
                        "detections",
                        stamp + PERCEPTION_LATENCY_NS,
                        dets,
                        stamp,
                        "camera_front",
                    )
                )
            elif lagged:  # no stamp, short camera name: matched causally on log time
                doc = {"camera": CAMERA_SHORT_NAME, "objects": [d.as_json() for d in dets]}
                recs.append(Rec(topic, "json", published, doc, stamp))
            else:
                doc = {
                    "stamp_ns": stamp,
                    "camera": cam_topic,
                    "objects": [d.as_json() for d in dets],
                }
                recs.append(Rec(topic, "json", stamp + PERCEPTION_LATENCY_NS, doc, stamp))
        if spec.fmt == "foxglove":  # boxes + labels a viewer overlays on the image
            recs.append(
                Rec(
                    ANNOTATIONS,
                    "detections",
                    stamp + PERCEPTION_LATENCY_NS,
                    exact,
                    stamp,
                    "camera_front",
                )
            )
        gt = {
            "stamp_ns": stamp,
            "in_view": in_view,
            "anomaly": in_view,
            "kind": kind,
            "object": f"{anomalies[0].label} {anomalies[0].predicate}" if anomalies else None,
        }
        recs.append(Rec("/groundtruth/anomaly", "json", stamp, gt, stamp))
        key = anomalies or [d for d in exact if d.label in ("stop sign", "traffic light")]
        inside = [d for d in key if d.box[0] > 2 and d.box[2] < img.shape[1] - 2]
        score = -min(
            (abs(d.box[3] - d.box[1] - _PREVIEW_PX.get(d.anomaly or "", 32.0)) for d in inside),
            default=1e9,
        )
        if anomalies and inside:
            score += 1e6
        if best is None or score > best[0]:
            best = (score, img)
    period = round(1e9 / SPEED_RATE_HZ)
    for j in range(int(spec.duration_s * SPEED_RATE_HZ)):
        t_ns = spec.start_ns + j * period
        recs.append(
            Rec("/vehicle/speed", "float32", t_ns, round(world.ego_at(j / SPEED_RATE_HZ)[1], 3))
        )
    entry = {
        "domain": "driving",
        "scenario": spec.scenario,
        "anomaly_intervals": _intervals(stamps, flags),
        "success": None,
        "distractor": None,
    }
    assert best is not None
    return recs, entry, best[1], sum(flags)


def generate_manip(spec: LogSpec) -> tuple[list[Rec], dict[str, Any], np.ndarray, int]:
    """Records, ground-truth entry, preview frame and in-view frame count of one episode."""
    ep = ManipEpisode(spec)
    stamps = _frame_stamps(spec, np.random.default_rng(spec.seed + 2))
    recs: list[Rec] = []
    dis = next((it for it in ep.items if it.kind == "distractor"), None)
    semantic = spec.scenario == "semantic_distractor"
    kind = spec.scenario if dis is not None else None
    preview: np.ndarray | None = None
    for k in range(int(spec.duration_s) + 1):
        t_ns = spec.start_ns + k * 1_000_000_000
        if t_ns <= stamps[-1]:
            recs.append(Rec("/task", "text", t_ns, ep.task))
    for i, stamp in enumerate(stamps):
        t = (stamp - spec.start_ns) / 1e9
        img, items = render_manip(ep, t)
        if i == len(stamps) // 4:
            preview = img
        if spec.camera == "h264":
            recs.append(Rec(CAMERA_TOP_VIDEO, "h264", stamp, img, stamp, "camera_top"))
        else:
            recs.append(Rec(CAMERA_TOP, "jpeg", stamp, _jpeg(img), stamp, "camera_top"))
        objects = [
            {
                "label": it.label,
                "predicate": "",
                "description": it.description,
                "box": list(it.box()),
                "distractor": it.kind == "distractor",
            }
            for it in items
        ]
        doc = {
            "stamp_ns": stamp,
            "block_color": spec.block_color,
            "bowl_color": spec.bowl_color,
            "objects": objects,
        }
        recs.append(Rec("/scene/objects", "json", stamp, doc, stamp))
        gt = {
            "stamp_ns": stamp,
            "in_view": dis is not None,
            "anomaly": semantic,
            "kind": kind,
            "object": dis.label if dis else None,
        }
        recs.append(Rec("/groundtruth/anomaly", "json", stamp, gt, stamp))
    recs.append(
        Rec(
            "/episode/outcome",
            "json",
            stamps[-1] + 1_000_000,
            {"success": bool(spec.success), "reward": ep.reward},
        )
    )
    entry = {
        "domain": "manipulation",
        "scenario": spec.scenario,
        "anomaly_intervals": [[stamps[0], stamps[-1]]] if semantic else [],
        "success": bool(spec.success),
        "distractor": dis.label if dis else None,
    }
    assert preview is not None
    return recs, entry, preview, len(stamps) if semantic else 0


def generate_log(spec: LogSpec, root: Path) -> LogResult:
    """Render, and write under ``root``, one sample log."""
    fn: Callable[[LogSpec], tuple[list[Rec], dict[str, Any], np.ndarray, int]]
    fn = generate_drive if spec.domain == "driving" else generate_manip
    recs, entry, preview, n_in = fn(spec)
    recs = as_video(recs, spec.rate_hz)  # an H.264 camera's frames become its packets
    files = write_log(root / spec.relpath, spec.fmt, recs)
    n_frames = sum(1 for r in recs if r.kind in ("jpeg", "raw", "h264"))
    return LogResult(spec, files, entry, preview, n_frames, n_in)


def select(names: Iterable[str] | None = None) -> list[LogSpec]:
    """The specs named (by ``name`` or ``relpath``), or all of them."""
    if names is None:
        return list(SAMPLE_SET)
    wanted = set(names)
    chosen = [s for s in SAMPLE_SET if s.name in wanted or s.relpath in wanted]
    unknown = wanted - {s.name for s in chosen} - {s.relpath for s in chosen}
    if unknown:
        raise SampleWriteError(
            f"unknown sample log(s) {sorted(unknown)!r}; see logscan_samplegen.SAMPLE_SET"
        )
    return chosen


def write_groundtruth(root: Path, results: Sequence[LogResult]) -> Path:
    """``groundtruth.json`` in the documented format, keys sorted."""
    doc = {
        "version": 1,
        "logs": {
            r.spec.relpath: r.groundtruth for r in sorted(results, key=lambda r: r.spec.relpath)
        },
    }
    path = root / "groundtruth.json"
    atomic_write_text(path, json.dumps(doc, sort_keys=True, indent=1) + "\n")
    return path


def generate_samples(
    root: Path | str,
    names: Iterable[str] | None = None,
    *,
    contact_sheet: bool = True,
    progress: Callable[[LogSpec], None] | None = None,
) -> SampleSet:
    """Write the sample logs (all, or those in ``names``) plus ground truth under ``root``."""
    root = Path(root)
    out = SampleSet(root)
    for spec in select(names):
        if progress is not None:
            progress(spec)
        out.logs.append(generate_log(spec, root))
    write_groundtruth(root, out.logs)
    if contact_sheet:
        png = write_contact_sheet(out.logs)
        atomic_write_bytes(root / "contact_sheet.png", png)
    return out


__all__ = [
    "LogResult",
    "SampleSet",
    "generate_drive",
    "generate_log",
    "generate_manip",
    "generate_samples",
    "select",
    "write_groundtruth",
]
