"""Write a contextual drive: the front camera at 10 Hz and its perception, with or without ids.

The same topics, frame ids, stamp jitter, perception lag (40-140 ms) and detection drop
rate as the street drives (:func:`.generate.write_drive`); boxes come from the camera model
(:mod:`.camera`) with +-0.8 px of jitter. A drive without track ids logs an empty
``Detection2D.id`` (vision_msgs) or no ``tracking_id`` key (JSON). The ground-truth
interval is the span of frames in which the drive's contextual condition is in view.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np

from logscan_evalgen.camera import FPS, CtxDrive
from logscan_evalgen.ctxrender import ctx_frame
from logscan_evalgen.write import DRIVE_CAM, DROP_P, T0, RosMcap, drive_perception

#: Box jitter, px (uniform, each edge): the street drives' (``generate.write_drive``).
JITTER_PX = 0.8


def write_ctx_drive(d: CtxDrive, root: Path, index: int) -> tuple[str, dict[str, Any]]:
    """Write ``d`` under ``root`` (its start time set by ``index``); (path, truth record)."""
    rng = np.random.default_rng(d.seed)
    rnd = random.Random(d.seed)
    log = RosMcap()
    base = T0 + index * 100 * 10**9
    period = 10**9 // FPS
    in_view: list[int] = []
    frames: list[int] = []
    for k, t in enumerate(d.times):
        stamp = base + k * period + rnd.randint(0, 2_000_000)
        seen = d.seen(t)
        log.add(
            DRIVE_CAM,
            "sensor_msgs/msg/CompressedImage",
            stamp + 4_000_000,
            log.image(ctx_frame(d, t, seen, rng), stamp, "camera_front_optical_frame"),
        )
        if d.holds(t, seen):
            in_view.append(stamp + 4_000_000)
            frames.append(k)
        dets = []
        for s in seen:
            if rnd.random() < DROP_P:
                continue
            label, pred = s.kind.phrase(d.style)
            dets.append(
                {
                    "label": label,
                    "pred": pred,
                    "box": tuple(v + rnd.uniform(-JITTER_PX, JITTER_PX) for v in s.box),
                    "track": s.actor.track,
                    "score": round(min(0.99, max(0.35, rnd.gauss(0.8, 0.08))), 3),
                }
            )
        lag = rnd.randint(40, 140) * 1_000_000
        topic, typ, msg = drive_perception(log, d.convention, stamp, dets, ids=d.track_ids)
        log.add(topic, typ, stamp + lag, msg)
    if frames and len(frames) != frames[-1] - frames[0] + 1:
        raise ValueError(f"{d.name}: the contextual condition is not one span")
    rel = f"{d.name}.mcap"
    log.write(root / rel)
    return rel, {
        "anomaly_intervals": [[in_view[0], in_view[-1]]] if in_view else [],
        "distractor": None,
        "domain": "driving",
        "scenario": d.scenario,
        "success": None,
    }


__all__ = ["JITTER_PX", "write_ctx_drive"]
