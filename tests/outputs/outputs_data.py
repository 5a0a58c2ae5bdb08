"""Builders of a small synthetic scan (frames, descriptions, scores, verdicts, intervals) shared by the output tests."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from logscan.intervals import build_intervals, fuse
from logscan.records import (
    DetectorScore,
    Frame,
    FrameResult,
    Interval,
    ObjectVerdict,
    SceneDescription,
    SceneObject,
    Verdict,
)

T0 = 1_700_000_000_000_000_000
STEP = 500_000_000  # 2 Hz
THRESHOLDS = {"knn": 1.0, "mahalanobis": 5.0}


@dataclass
class Scan:
    frames: list[Frame]
    descriptions: list[SceneDescription]
    results: list[FrameResult]
    intervals: list[Interval]


def _image(i: int, h: int = 96, w: int = 128) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    img[..., 2] = (i * 23) % 256
    img[20:60, 30 + i % 40 : 60 + i % 40] = (255, 255, 0)
    return img


def make_scan(
    *,
    log: str = "driving/run_a.mcap",
    topic: str = "/camera/front/image/compressed",
    n: int = 20,
    anomalous: tuple[int, ...] = (6, 7, 9, 10, 15),
    label: str = "stop sign",
    predicate: str = "on a billboard",
    reason: str = "a stop sign on a billboard is not a traffic control",
    encoded: bool = True,
    first_id: int = 0,
) -> Scan:
    """``n`` frames of one log at 2 Hz; frames in ``anomalous`` score high and get an anomaly verdict."""
    frames, descs, results = [], [], []
    for i in range(n):
        img = _image(i)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        assert ok
        t = T0 + i * STEP
        digest = hashlib.sha256(f"{log}{topic}{i}".encode()).hexdigest()
        frames.append(
            Frame(
                log,
                topic,
                t,
                img,
                digest,
                stamp_ns=t,
                encoded=buf.tobytes() if encoded else None,
                encoded_format="jpeg" if encoded else None,
            )
        )
        bad = i in anomalous
        objs = (
            SceneObject("car", "driving ahead", (5.0, 50.0, 40.0, 90.0), 0.9),
            SceneObject(
                label, predicate if bad else "at an intersection", (30.0, 20.0, 60.0, 60.0), 0.8
            ),
        )
        desc = SceneDescription(objs, "logged", {"speed": "8.0"}, t)
        descs.append(desc)
        knn = 2.0 + 0.1 * i if bad else 0.2 + 0.01 * i
        maha = 3.0 + (4.0 if i in anomalous[:2] else 0.0)
        verdict = Verdict(
            label="anomaly" if bad else "normal",
            score=0.9 if bad else 0.1,
            objects=(
                ObjectVerdict("car driving ahead", "cars are expected on roads", False),
                ObjectVerdict(objs[1].phrase, reason if bad else "expected", bad),
            ),
            raw="raw answer",
            backend="local",
            model="smollm2-135m",
        )
        scores = tuple(
            DetectorScore(d, s, THRESHOLDS[d], s > THRESHOLDS[d])
            for d, s in (("knn", knn), ("mahalanobis", maha))
        )
        results.append(FrameResult(log, topic, t, digest, desc, scores, verdict))
    flags = {d: np.array([d in r.flagged_by for r in results]) for d in THRESHOLDS}
    flags["llm"] = np.array(
        [r.verdict is not None and r.verdict.label == "anomaly" for r in results]
    )
    fused = fuse(flags)
    results = [
        FrameResult(r.log, r.topic, r.t_ns, r.digest, r.description, r.scores, r.verdict, bool(f))
        for r, f in zip(results, fused, strict=True)
    ]
    results, intervals = build_intervals(results, max_gap_frames=1, min_frames=1, first_id=first_id)
    return Scan(frames, descs, results, intervals)


# -- HTML report fixtures ---------------------------------------------------------

EVIL_LOG = "manip/<b>evil</b>.bag"
EVIL_LABEL = "<script>alert(1)</script>"
EVIL_REASON = '<img src=x onerror=alert(2)> & "quotes"'


@dataclass
class Report:
    run_dir: Path
    index: Path
    scans: list[Scan]


def build_report(run_dir: Path, *, thumbs: bool = True) -> Report:
    """A run with a benign log and one whose names, labels and LLM answers carry markup."""
    import pandas as pd

    from logscan.outputs.html import write_report
    from logscan.outputs.tables import intervals_frame, results_frame
    from logscan.outputs.thumbs import write_thumbnail

    a = make_scan()
    b = make_scan(
        log=EVIL_LOG,
        topic="/camera/<i>top</i>",
        n=12,
        anomalous=(3, 4, 5),
        label=EVIL_LABEL,
        reason=EVIL_REASON,
        first_id=len(a.intervals),
    )
    frames = results_frame(a.results + b.results)
    if thumbs:
        frames["thumb"] = [write_thumbnail(run_dir, f, width=160) for f in a.frames + b.frames]
    intervals = intervals_frame(a.intervals + b.intervals)
    meta = {
        "detectors": {"knn": {"driving": {"threshold": 1.0, "kind": "image"}}, "mahalanobis": {}},
        "models": {"describer": "logged annotations", "llm": "<em>smollm2</em>"},
        "llm": {"backend": "local", "model": "SmolLM2-135M"},
        "llm_note": "Judged by a small embedded model: treat verdicts as weak evidence.",
        "rrd": {a.frames[0].log: "recordings/run_a.rrd", EVIL_LOG: "recordings/evil.rrd"},
        "created": "2026-12-13T13:00:00Z",
        "root": "sample_logs",
    }
    extra = [("Evaluation", '<table id="eval"><tr><td>AUROC</td><td>0.91</td></tr></table>')]
    assert isinstance(frames, pd.DataFrame)
    index = write_report(run_dir, frames, intervals, meta, extra_sections=extra)
    return Report(run_dir, index, [a, b])
