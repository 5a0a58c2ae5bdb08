"""Benchmark the LLM monitor: the server path (issue 4) and the embedded backends (issue 14).

``--part server``: 200 frames whose descriptions repeat (40 unique, as
consecutive frames of a log do), loopback server latency 200 ms. Measures, on
the same server: ``sequential`` (one uncached request per frame, one at a
time), ``monitor`` (logscan's Monitor with a fresh SQLite cache: dedup +
concurrency) and ``warm`` (the same Monitor again over the filled cache).

``--part local``: the embedded SmolLM2-135M through ``local`` (transformers +
torch, the default, no source build) against ``llamacpp`` (llama-cpp-python,
the baseline), in the same process on the same 20 driving descriptions with the
full driving prompt: load time (GGUF conversion, and from the converted copy),
decode tokens/s (greedy, 64 tokens), seconds per description with the prompt
prefix kept in the KV cache and without it, and how far the two backends' label
scores P(anomaly) agree. Ratios are local/llamacpp speed (>1: local is faster).
The llamacpp side is skipped, saying so, when llama-cpp-python is not installed.

Usage: python bench/llm.py [--part server|local|all] [--frames 200] [--unique 40]
       [--latency 0.2] [--concurrency 8] [--cold N] [--out F]
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "llm"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fakeserver import FakeLLMServer
from llm_quality import ANOMALOUS, NORMAL, scene

from logscan._io import atomic_write_text
from logscan.cache import Cache
from logscan.llm import Monitor, OpenAIBackend, make_backend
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


def bench_server(args: argparse.Namespace) -> dict[str, Any]:
    """The monitor over the loopback server: naive loop vs dedup + concurrency vs warm cache."""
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
    return result


# --------------------------------------------------------------------------- embedded backends
def _complete(backend: Any, req: Any) -> Any:
    return asyncio.run(backend.complete(req))


def _decode_rate(backend: Any, n: int = 64) -> float:
    """Greedy decode tokens/s after a short chat prompt (the engines' own generate loops)."""
    messages = [{"role": "user", "content": "Describe a quiet street with parked cars."}]
    from logscan.llm.local import chat_prompt

    if backend.name == "llamacpp":
        llm = backend.load()
        prompt = chat_prompt(messages, str(llm.metadata.get("tokenizer.chat_template", "")))
        llm.reset()
        t0 = time.perf_counter()
        out = llm.create_completion(prompt, max_tokens=n, temperature=0.0, stop=[])
        dt = time.perf_counter() - t0
        return out["usage"]["completion_tokens"] / dt
    import torch

    backend.load()
    ids = backend.tokenize(chat_prompt(messages, backend._template))
    with torch.inference_mode():
        t0 = time.perf_counter()
        out = backend._model.generate(
            torch.tensor([ids]), attention_mask=torch.ones(1, len(ids), dtype=torch.long),
            max_new_tokens=n, min_new_tokens=n, do_sample=False, top_p=None, top_k=None,
            pad_token_id=0,
        )  # fmt: skip
        dt = time.perf_counter() - t0
    return (out.shape[1] - len(ids)) / dt


def _reset_prefix(backend: Any) -> None:
    if backend.name == "llamacpp":
        if backend._llm is not None:
            backend._llm.reset()
    else:
        backend._kv, backend._kv_ids = None, []


def bench_backend(name: str, opts: dict[str, Any], cold: int) -> dict[str, Any]:
    """Load, decode and score the 20 driving descriptions with one embedded backend."""
    out: dict[str, Any] = {"backend": name}
    with tempfile.TemporaryDirectory() as tmp:
        extra = {"convert_dir": tmp} if name == "local" else {}
        backend = make_backend(name, n_ctx=4096, **opts, **extra)
        t0 = time.perf_counter()
        backend.load()
        out["load_s"] = round(time.perf_counter() - t0, 2)
        if name == "local":  # the second load reads the converted copy
            again = make_backend(name, n_ctx=4096, **opts, **extra)
            t0 = time.perf_counter()
            again.load()
            out["load_s_converted"] = round(time.perf_counter() - t0, 2)
            out["load_s_gguf"] = out.pop("load_s")
            out["load_s"] = out["load_s_converted"]
            del again
    out["decode_tok_s"] = round(_decode_rate(backend), 1)
    mon = Monitor(backend, profile="driving")
    descs = [scene(p) for p in NORMAL + ANOMALOUS]
    reqs = [mon.request_for(d, list(range(len(d.objects)))) for d in descs]
    _reset_prefix(backend)
    e0, r0 = backend.evaluated_tokens, backend.reused_tokens
    t0 = time.perf_counter()
    first = _complete(backend, reqs[0])
    out["first_s_incl_prefix"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    rest = [_complete(backend, r) for r in reqs[1:]]
    warm = (time.perf_counter() - t0) / (len(reqs) - 1)
    out["s_per_description_warm_prefix"] = round(warm, 3)
    out["prompt_tokens_evaluated"] = backend.evaluated_tokens - e0
    out["prompt_tokens_reused"] = backend.reused_tokens - r0
    times = []
    for r in reqs[1 : 1 + cold]:
        _reset_prefix(backend)
        t0 = time.perf_counter()
        _complete(backend, r)
        times.append(time.perf_counter() - t0)
    out["s_per_description_no_prefix_cache"] = round(sum(times) / len(times), 3)
    out["prefix_cache_speedup"] = round(sum(times) / len(times) / warm, 1)
    out["scores"] = [round(float(a.p_anomaly), 5) for a in [first, *rest]]
    return out


def bench_local(args: argparse.Namespace) -> dict[str, Any]:
    """``local`` (transformers) vs ``llamacpp`` on the same model, prompts and machine."""
    import numpy as np
    from sklearn.metrics import roc_auc_score

    opts = {"model_path": args.model_path} if args.model_path else {}
    truth = [0] * len(NORMAL) + [1] * len(ANOMALOUS)
    result: dict[str, Any] = {"descriptions": len(truth)}
    runs = {"local": bench_backend("local", opts, args.cold)}
    if importlib.util.find_spec("llama_cpp") is not None:
        runs["llamacpp"] = bench_backend("llamacpp", opts, args.cold)
    else:
        result["llamacpp"] = "skipped: llama-cpp-python is not installed (logscan[llamacpp])"
    for name, r in runs.items():
        r["auroc"] = round(float(roc_auc_score(truth, r["scores"])), 3)
        r["anomaly_labels_at_0.5"] = sum(s >= 0.5 for s in r["scores"])
        result[name] = r
    if "llamacpp" in runs:
        a, b = np.array(runs["local"]["scores"]), np.array(runs["llamacpp"]["scores"])
        la, lb = np.log(a / (1 - a)), np.log(b / (1 - b))
        result["agreement"] = {
            "max_abs_diff_p": round(float(np.abs(a - b).max()), 4),
            "mean_abs_diff_p": round(float(np.abs(a - b).mean()), 4),
            "pearson_logit": round(float(np.corrcoef(la, lb)[0, 1]), 4),
            "same_label_at_0.5": int(((a >= 0.5) == (b >= 0.5)).sum()),
            "same_ranking_pairs": round(_pair_agreement(a, b), 3),
        }
        ll, lc = runs["local"], runs["llamacpp"]
        result["ratio_local_vs_llamacpp"] = {
            "load_speed": round(lc["load_s"] / ll["load_s"], 2),
            "decode_tok_s": round(ll["decode_tok_s"] / lc["decode_tok_s"], 2),
            "description_speed_warm_prefix": round(
                lc["s_per_description_warm_prefix"] / ll["s_per_description_warm_prefix"], 2
            ),
        }
    return result


def _pair_agreement(a: Any, b: Any) -> float:
    """Fraction of description pairs both backends order the same way (Kendall-style)."""
    n, same, total = len(a), 0, 0
    for i in range(n):
        for j in range(i + 1, n):
            if a[i] == a[j] or b[i] == b[j]:
                continue
            total += 1
            same += (a[i] > a[j]) == (b[i] > b[j])
    return same / total if total else 1.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("server", "local", "all"), default="all")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--unique", type=int, default=40)
    ap.add_argument("--latency", type=float, default=0.2)
    ap.add_argument("--concurrency", type=int, default=8)
    ap.add_argument("--model-path", type=Path, help="GGUF for the embedded backends")
    ap.add_argument("--cold", type=int, default=5, help="descriptions timed without prefix cache")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    result: dict[str, Any] = {}
    if args.part in ("server", "all"):
        result["server"] = bench_server(args)
    if args.part in ("local", "all"):
        result["embedded"] = bench_local(args)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")


if __name__ == "__main__":
    main()
