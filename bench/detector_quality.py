"""Quality of every detector on sample_logs/ under the paper's protocol (exact descriptions).

Fits one bundle per domain on ``sample_logs/nominal`` (calibration split by
log), scores every evaluated log at 2 Hz and reports, per detector:

* driving: TPR = anomaly intervals with at least one flagged 2 Hz step / all
  intervals; TNR = unflagged steps / all steps outside anomaly intervals;
* manipulation: the fraction of semantic- and of neutral-distractor episodes
  with a flagged step (semantic: while the distractor is in view, the ground-truth
  interval; neutral: anywhere in the episode), plus the step false-positive rate
  of baseline episodes.

Usage: ``python bench/detector_quality.py [--samples sample_logs] [--json out.json]``.
Reads ground truth only here, never inside a detector.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from logscan._io import atomic_write_text
from logscan.describe import DescribeContext, make_describer
from logscan.detectors import DetectorBundle, fit_bundle
from logscan.logs import find_logs, open_log, sample_frames
from logscan.records import Message, SceneDescription

DETECTORS = ("mahalanobis", "autoencoder", "scod", "embedding")
MAX_WIDTH = 320


@dataclass
class LogData:
    rel: str
    domain: str
    images: list[np.ndarray] = field(default_factory=list)
    descriptions: list[SceneDescription] = field(default_factory=list)
    t_ns: list[int] = field(default_factory=list)


def _shrink(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    if w <= MAX_WIDTH:
        return img
    return cv2.resize(img, (MAX_WIDTH, round(h * MAX_WIDTH / w)), interpolation=cv2.INTER_AREA)


def read_log(path: Path, root: Path) -> LogData:
    """Sample the first camera at 2 Hz and describe it from the logged perception."""
    describer = make_describer("annotations")
    with open_log(path) as lg:
        info = lg.info
        domain = "manipulation" if info.topics_with_role("task") else "driving"
        small = [t.name for t in info.topics if t.role in ("perception", "task", "scene")]
        messages: dict[str, list[Message]] = {t: [] for t in small}
        for msg in lg.messages(topics=small):
            messages[msg.topic].append(msg)
        data = LogData(str(path.relative_to(root)), domain)
        cams = info.topics_with_role("camera")
        if not cams:
            return data
        frames = list(sample_frames(lg, cams[0].name, rate_hz=2.0))
        descs = describer.describe(frames, DescribeContext(info=info, messages=messages))
        for f, d in zip(frames, descs, strict=True):
            data.images.append(_shrink(f.image))
            data.descriptions.append(d)
            data.t_ns.append(f.t_ns)
    return data


def _in_intervals(t: Sequence[int], intervals: Sequence[Sequence[int]]) -> np.ndarray:
    t_arr = np.asarray(t, dtype=np.int64)
    inside = np.zeros(len(t_arr), dtype=bool)
    for a, b in intervals:
        inside |= (t_arr >= a) & (t_arr <= b)
    return inside


def evaluate(samples: Path) -> dict[str, object]:
    truth = json.loads((samples / "groundtruth.json").read_text())["logs"]
    t0 = time.perf_counter()
    logs = []
    for p in find_logs(samples):
        logs.append(read_log(p, samples))
        print(
            f"read {logs[-1].rel}: {len(logs[-1].t_ns)} frames ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
        )
    read_s = time.perf_counter() - t0
    report: dict[str, object] = {
        "read_s": round(read_s, 1),
        "frames": sum(len(x.t_ns) for x in logs),
    }
    for domain in ("driving", "manipulation"):
        nominal = [x for x in logs if x.domain == domain and x.rel.startswith("nominal/")]
        evals = [x for x in logs if x.domain == domain and not x.rel.startswith("nominal/")]
        images = [im for x in nominal for im in x.images]
        descs = [d for x in nominal for d in x.descriptions]
        groups = [x.rel for x in nominal for _ in x.t_ns]
        t1 = time.perf_counter()
        bundle = fit_bundle(
            DETECTORS, images=images, descriptions=descs, seed=0, groups=groups, image_groups=groups
        )
        fit_s = time.perf_counter() - t1
        print(f"{domain}: fitted on {len(images)} frames in {fit_s:.0f} s", file=sys.stderr)
        scores: dict[str, dict[str, np.ndarray]] = {}
        for x in evals:
            s = bundle.score_images(x.images)
            s.update(bundle.score_descriptions(x.descriptions))
            scores[x.rel] = s
        report[domain] = {
            "n_nominal_frames": len(images),
            "fit_s": round(fit_s, 1),
            "fit_s_per_detector": {n: bundle.info[n]["fit_s"] for n in DETECTORS},
            "thresholds": bundle.thresholds,
            "detectors": {n: _metrics(domain, n, evals, scores, truth, bundle) for n in DETECTORS},
        }
    return report


def _metrics(
    domain: str,
    name: str,
    evals: Sequence[LogData],
    scores: dict[str, dict[str, np.ndarray]],
    truth: dict[str, dict[str, object]],
    bundle: DetectorBundle,
) -> dict[str, float]:
    if domain == "driving":
        tp = n_int = tn = n_out = 0
        for x in evals:
            flags = bundle.flag(name, scores[x.rel][name])
            intervals = truth[x.rel]["anomaly_intervals"]  # type: ignore[index]
            for a, b in intervals:  # type: ignore[union-attr]
                n_int += 1
                tp += bool(flags[_in_intervals(x.t_ns, [(a, b)])].any())
            outside = ~_in_intervals(x.t_ns, intervals)  # type: ignore[arg-type]
            n_out += int(outside.sum())
            tn += int((~flags[outside]).sum())
        return {
            "TPR": round(tp / max(1, n_int), 3),
            "TNR": round(tn / max(1, n_out), 3),
            "intervals": n_int,
        }
    flagged: dict[str, list[bool]] = defaultdict(list)
    base_fp = base_n = 0
    for x in evals:
        scen = str(truth[x.rel]["scenario"])
        flags = bundle.flag(name, scores[x.rel][name])
        if scen == "baseline":
            base_fp += int(flags.sum())
            base_n += len(flags)
            continue
        # Semantic distractors: flagged while in view (the ground-truth interval).
        # Neutral ones are no anomaly (empty intervals): any flag in the episode counts.
        intervals = truth[x.rel]["anomaly_intervals"]
        inside = _in_intervals(x.t_ns, intervals) if intervals else np.ones(len(flags), bool)  # type: ignore[arg-type]
        flagged[scen].append(bool(flags[inside].any()))
    return {
        "semantic_flagged": round(float(np.mean(flagged["semantic_distractor"])), 3),
        "neutral_flagged": round(float(np.mean(flagged["neutral_distractor"])), 3),
        "baseline_step_fpr": round(base_fp / max(1, base_n), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=Path, default=Path("sample_logs"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--threads", type=int, default=None, help="torch threads (1 is fastest on a busy box)"
    )
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    report = evaluate(args.samples)
    text = json.dumps(report, indent=2, sort_keys=True, default=float)
    print(text)
    if args.json:
        atomic_write_text(args.json, text)


if __name__ == "__main__":
    main()
