"""Benchmark the LLM monitor against the loopback server (issue 4).

200 frames whose descriptions repeat (40 unique, as consecutive frames of a
log do), server latency 200 ms. Measures, on the same server:

* ``sequential``: one uncached request per frame, one at a time (the naive loop);
* ``monitor``: logscan's Monitor with a fresh SQLite cache (dedup + concurrency);
* ``warm``: the same Monitor run again over the now-filled cache.

Prints JSON with wall times and the ratios sequential/monitor and sequential/warm.
Usage: python bench/llm.py [--frames 200] [--unique 40] [--latency 0.2] [--concurrency 8] [--out F]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "llm"))

from fakeserver import FakeLLMServer

from logscan._io import atomic_write_text
from logscan.cache import Cache
from logscan.llm import Monitor, OpenAIBackend
from logscan.records import SceneDescription, SceneObject

OBJECTS = ["car", "truck", "bus", "pedestrian", "cyclist", "traffic light", "tree", "building"]
PREDICATES = [
    "on the road",
    "near the road",
    "on the sidewalk",
    "at an intersection",
    "on a billboard",
]


def descriptions(frames: int, unique: int) -> list[SceneDescription]:
    """``unique`` distinct scenes, each held for ``frames / unique`` consecutive frames."""
    scenes = []
    for i in range(unique):
        objs = tuple(
            SceneObject(OBJECTS[(i + j) % len(OBJECTS)], PREDICATES[(i * 3 + j) % len(PREDICATES)])
            for j in range(2 + i % 3)
        )
        scenes.append(SceneDescription(objs, "bench"))
    per = max(1, frames // unique)
    return [
        SceneDescription(scenes[min(i // per, unique - 1)].objects, "bench", t_ns=i * 500_000_000)
        for i in range(frames)
    ]


async def sequential(
    backend: OpenAIBackend, monitor: Monitor, descs: list[SceneDescription]
) -> float:
    """The naive loop: render and send one request per frame, waiting for each."""
    t0 = time.perf_counter()
    try:
        for d in descs:
            await backend.complete(monitor.request_for(d, list(range(len(d.objects)))))
    finally:
        await backend.aclose()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--unique", type=int, default=40)
    ap.add_argument("--latency", type=float, default=0.2)
    ap.add_argument("--concurrency", type=int, default=8)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    descs = descriptions(args.frames, args.unique)
    with FakeLLMServer(latency_s=args.latency) as server, tempfile.TemporaryDirectory() as tmp:
        backend = OpenAIBackend(
            base_url=server.base_url, model="fake", concurrency=args.concurrency
        )
        probe = Monitor(backend)
        seq_s = asyncio.run(sequential(backend, probe, descs))
        n_seq = len(server.chat_requests)
        cache = Cache(Path(tmp) / "bench.sqlite")
        mon = Monitor(backend, cache=cache, concurrency=args.concurrency)
        t0 = time.perf_counter()
        verdicts = mon.judge(descs)
        mon_s = time.perf_counter() - t0
        n_mon = len(server.chat_requests) - n_seq
        warm = Monitor(backend, cache=cache, concurrency=args.concurrency)
        t0 = time.perf_counter()
        warm.judge(descs)
        warm_s = time.perf_counter() - t0
        n_warm = len(server.chat_requests) - n_seq - n_mon
        cache.close()
    result = {
        "frames": args.frames,
        "unique_descriptions": len({d.digest() for d in descs}),
        "latency_s": args.latency,
        "concurrency": args.concurrency,
        "sequential_s": round(seq_s, 3),
        "sequential_requests": n_seq,
        "monitor_s": round(mon_s, 3),
        "monitor_requests": n_mon,
        "monitor_dedup_hits": mon.stats.dedup_hits,
        "warm_s": round(warm_s, 4),
        "warm_requests": n_warm,
        "speedup_monitor": round(seq_s / mon_s, 1),
        "speedup_warm": round(seq_s / warm_s, 1),
        "anomaly_verdicts": sum(v.label == "anomaly" for v in verdicts),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")


if __name__ == "__main__":
    main()
