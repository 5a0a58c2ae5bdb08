"""Throughput of each detector on this CPU at batch 32, and fit time on the sample nominal set.

Image detectors: frames/s for one batch of 32 sampled frames (backbone
included for the feature detectors; the backbone alone is reported too).
Text detector: descriptions/s, cold (every phrase new to the encoder) and
warm (phrases memoised, the common case within a log). Fit time is
``fit_bundle`` on ``sample_logs/nominal`` per domain.

Usage: ``python bench/detectors.py [--samples sample_logs] [--threads N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from detector_quality import LogData, read_log

from logscan.detectors import fit_bundle
from logscan.detectors.embedding import shared_encoder
from logscan.detectors.features import FeatureDetector, shared_extractor
from logscan.logs import find_logs

BATCH = 32


def _rate(fn: Callable[[], object], n: int, repeats: int = 2) -> float:
    """Items per second of ``fn()`` processing ``n`` items (best of ``repeats``)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return round(n / best, 1)


def bench_domain(sel: list[LogData]) -> dict[str, object]:
    """Fit a bundle on one domain's nominal logs and time scoring at batch 32."""
    images = [im for x in sel for im in x.images]
    descs = [d for x in sel for d in x.descriptions]
    groups = [x.rel for x in sel for _ in x.t_ns]
    t = time.perf_counter()
    bundle = fit_bundle(
        ["mahalanobis", "autoencoder", "scod", "embedding"],
        images=images,
        descriptions=descs,
        groups=groups,
        image_groups=groups,
    )
    res: dict[str, object] = {
        "n_frames": len(images),
        "frame_shape": list(images[0].shape),
        "fit_bundle_s": round(time.perf_counter() - t, 1),
        "fit_s": {n: bundle.info[n]["fit_s"] for n in bundle.detectors},
    }
    batch = images[:BATCH]
    fe = shared_extractor()
    feats = fe.extract(batch)
    rates = {"backbone_only": _rate(lambda: fe.extract(batch), len(batch))}
    for name in ("mahalanobis", "scod", "autoencoder"):
        det = bundle[name]
        rates[name] = _rate(lambda d=det: bundle.score(d.name, batch), len(batch))
    maha, scod = bundle["mahalanobis"], bundle["scod"]
    assert isinstance(maha, FeatureDetector) and isinstance(scod, FeatureDetector)
    rates["mahalanobis_on_features"] = _rate(lambda: maha.score_samples(feats), len(batch))
    rates["scod_on_features"] = _rate(lambda: scod.score_samples(feats), len(batch))
    rates["all_image_detectors_shared"] = _rate(lambda: bundle.score_images(batch), len(batch))
    probe = descs[:BATCH]
    shared_encoder()._memo.clear()
    t = time.perf_counter()
    bundle.score("embedding", probe)
    rates["embedding_cold"] = round(len(probe) / (time.perf_counter() - t), 1)
    rates["embedding_warm"] = _rate(lambda: bundle.score("embedding", probe), len(probe))
    res["items_per_s_batch32"] = rates
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=Path, default=Path("sample_logs"))
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    nominal = args.samples / "nominal"
    logs = [read_log(p, args.samples) for p in find_logs(nominal)]
    out: dict[str, object] = {
        "torch_threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
    for domain in ("driving", "manipulation"):
        out[domain] = bench_domain([x for x in logs if x.domain == domain])
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
