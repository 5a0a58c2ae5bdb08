"""EfficientNet-Lite0 backbone options, measured against the shipped path (for bench/scan.py).

Each variant extracts features of the same ``n`` 640x480 frames, interleaved with
the baseline (the extractor before: ``torch.no_grad``, NCHW, batch 32) over
``repeat`` rounds, beside ``FeatureExtractor.extract`` as shipped now on each runtime
(``runtime = "auto"`` is ONNX Runtime where installed); medians of wall and process-CPU
seconds, frames/s, and the largest feature difference against the baseline (parity).
Then the MiniLM text encoder on both runtimes: a fresh encoder per round (what a scan
process pays: the load, then one forward pass per distinct text), texts/s and parity.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:480, 0:640]
    base = np.dstack([xx * 255 // 640, yy * 255 // 480, (xx + yy) * 127 // 1120 + 64])
    return [
        np.clip(base + rng.integers(-20, 21, base.shape), 0, 255).astype(np.uint8) for _ in range(n)
    ]


def measure_backbone(n: int = 48, repeat: int = 3) -> None:
    import torch

    from logscan.detectors.features import FeatureExtractor

    frames = _frames(n)
    ref = FeatureExtractor(runtime="torch")
    onnx = FeatureExtractor(runtime="onnxruntime")
    module = ref.module.eval()

    def shipped() -> np.ndarray:
        module.to(memory_format=torch.contiguous_format)  # as FeatureExtractor.module loads it
        return ref.extract(frames).pooled

    def shipped_onnx() -> np.ndarray:
        return onnx.extract(frames).pooled

    def variant(*, inference: bool, channels_last: bool, batch: int) -> Callable[[], np.ndarray]:
        def run() -> np.ndarray:
            out = []
            ctx = torch.inference_mode() if inference else torch.no_grad()
            fmt = torch.channels_last if channels_last else torch.contiguous_format
            mod = module.to(memory_format=fmt)  # in place; every variant sets its own
            with ctx:
                for i in range(0, n, batch):
                    x = ref.preprocess(frames[i : i + batch])
                    if channels_last:
                        x = x.contiguous(memory_format=torch.channels_last)
                    y = mod(x)
                    y = y[0] if isinstance(y, tuple) else y
                    out.append(y.float().reshape(y.shape[0], -1).numpy())
            return np.concatenate(out)

        return run

    shipped_onnx()  # the graph exported (once per machine) before anything is timed
    variants: dict[str, Callable[[], np.ndarray]] = {
        "before (no_grad, NCHW, batch 32)": variant(inference=False, channels_last=False, batch=32),
        "FeatureExtractor.extract, torch": shipped,
        "FeatureExtractor.extract, onnxruntime": shipped_onnx,
        "inference_mode": variant(inference=True, channels_last=False, batch=32),
        "inference_mode + channels_last": variant(inference=True, channels_last=True, batch=32),
        "inference_mode, batch 64": variant(inference=True, channels_last=False, batch=64),
        "inference_mode, batch 8": variant(inference=True, channels_last=False, batch=8),
        "no_grad, batch 1": variant(inference=False, channels_last=False, batch=1),
        "no_grad, batch 2": variant(inference=False, channels_last=False, batch=2),
        "no_grad, batch 4": variant(inference=False, channels_last=False, batch=4),
        "no_grad, batch 8": variant(inference=False, channels_last=False, batch=8),
        "no_grad, batch 16": variant(inference=False, channels_last=False, batch=16),
        "no_grad + channels_last, batch 8": variant(inference=False, channels_last=True, batch=8),
    }
    base = variants["before (no_grad, NCHW, batch 32)"]()
    walls: dict[str, list[float]] = {k: [] for k in variants}
    cpus: dict[str, list[float]] = {k: [] for k in variants}
    diffs: dict[str, float] = {}
    for _ in range(repeat):
        for name, fn in variants.items():
            c0, t0 = time.process_time(), time.perf_counter()
            got = fn()
            walls[name].append(time.perf_counter() - t0)
            cpus[name].append(time.process_time() - c0)
            diffs[name] = float(np.abs(got - base).max())
    print(
        f"# backbone: {n} frames 640x480, {torch.get_num_threads()} torch threads, {repeat} rounds"
    )
    b_wall = statistics.median(walls["before (no_grad, NCHW, batch 32)"])
    for name in variants:
        w, c = statistics.median(walls[name]), statistics.median(cpus[name])
        print(
            f"  {name:36s} {w:6.2f} s wall {c:6.2f} s cpu  {n / w:6.1f} frames/s  "
            f"{b_wall / w:4.2f}x  max |diff| {diffs[name]:.2e}"
        )

    measure_text(repeat)


def measure_text(repeat: int = 3, n: int = 200) -> None:
    """MiniLM on torch and on ONNX Runtime: a fresh encoder per round, ``n`` distinct texts."""
    from logscan.detectors.text import TextEncoder

    texts = [
        f"{a} {b} beside the road"
        for a in ("red", "small", "parked", "old", "tall")
        for b in ("car", "sign", "tree", "bench", "cone", "van", "kiosk", "pole")
    ] * 5
    texts = [f"{t} {i}" for i, t in enumerate(texts[:n])]  # fmt: skip
    TextEncoder(runtime="onnxruntime").encode(texts[:1])  # exported before timing
    walls: dict[str, list[float]] = {"torch": [], "onnxruntime": []}
    out: dict[str, np.ndarray] = {}
    for _ in range(repeat):
        for runtime in walls:
            t0 = time.perf_counter()
            out[runtime] = TextEncoder(runtime=runtime).encode(texts)
            walls[runtime].append(time.perf_counter() - t0)
    diff = float(np.abs(out["torch"] - out["onnxruntime"]).max())
    base = statistics.median(walls["torch"])
    print(
        f"# MiniLM: {len(texts)} texts, a fresh encoder per round (load included), {repeat} rounds"
    )
    for runtime, w in walls.items():
        m = statistics.median(w)
        print(f"  {runtime:36s} {m:6.2f} s wall  {len(texts) / m:6.1f} texts/s  {base / m:4.2f}x"
              f"  max |diff| {diff if runtime != 'torch' else 0.0:.2e}")  # fmt: skip
