"""Benchmark: the same scan on the local executor and on a local Ray cluster.

    python bench/ray.py                      # 6 generated driving logs, MiniLM detector, fake LLM
    python bench/ray.py --logs sample_logs --llm none --workers 2
    python bench/ray.py --windows            # a log 10x longer than the others, split

Each scan runs in a fresh interpreter (so both pay their own imports and model
loads), cold (empty cache) and then warm (same cache). The Ray run starts a
local cluster with ``--workers`` CPUs. Prints a table and writes the numbers as
JSON (``--json-out``). The default LLM is the loopback fake server of
``tests/llm/fakeserver.py`` with ``--latency`` seconds per answer, standing in
for a remote vLLM server; ``--llm none`` measures detectors only.

This file is named like the ``ray`` package: it never imports ray itself, and
the scans run in child interpreters that do not have this folder on their path.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]  # never shadow `ray`
REPO = HERE.parent

CHILD = r"""
import json, sys, time
from logscan.config import load_config
mode, root, out, overrides = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
cfg = load_config(None, overrides)
t, c = time.perf_counter(), time.process_time()
if mode == "ray":
    from logscan.distributed import RayOptions, run_ray
    opts = RayOptions(local_num_cpus=int(sys.argv[5]), outputs=sys.argv[6],
                      window_s=float(sys.argv[7]))
    run = run_ray(cfg, root, out, options=opts)
else:
    from logscan.pipeline import scan
    run = scan(root, cfg, out=out)
print("RESULT " + json.dumps({"scan_s": time.perf_counter() - t, "summary": run.summary,
      "driver_cpu_s": time.process_time() - c, "executor": run.meta.get("executor")}, default=str))
"""


def make_tree(root: Path, n_logs: int, duration_s: float, nominal_s: float | None = None) -> Path:
    """Write ``n_logs`` driving logs plus two nominal ones (``nominal_s`` long, default
    ``duration_s``) with the sample generator."""
    from logscan_samplegen.generate import generate_log
    from logscan_samplegen.scenarios import SAMPLE_SET

    base = [s for s in SAMPLE_SET if s.name.startswith("drive/")]
    drive = [
        s if i < len(base) else dataclasses.replace(s, name=f"{s.name}_r{i}", seed=s.seed + i)
        for i, s in ((i, base[i % len(base)]) for i in range(n_logs))
    ]
    nominal = [s for s in SAMPLE_SET if s.name.startswith("nominal/drive_")][:2]
    for spec in drive:
        generate_log(dataclasses.replace(spec, duration_s=duration_s), root)
    for spec in nominal:
        generate_log(dataclasses.replace(spec, duration_s=nominal_s or duration_s), root)
    return root


def run_child(
    mode: str,
    root: Path,
    out: Path,
    overrides: dict[str, Any],
    workers: int,
    outputs: str = "auto",
    window_s: float = 300.0,
) -> dict[str, Any]:
    env = dict(os.environ, OPENAI_API_KEY=os.environ.get("OPENAI_API_KEY", "bench-key"))
    args = [
        sys.executable,
        "-c",
        CHILD,
        mode,
        str(root),
        str(out),
        json.dumps(overrides),
        str(workers),
        outputs,
        str(window_s),
    ]
    t = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{mode} scan failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    result: dict[str, Any] = json.loads(line[len("RESULT ") :])
    result["process_s"] = wall
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=Path, help="log tree to scan (default: generate one)")
    ap.add_argument("--n-logs", type=int, default=6)
    ap.add_argument("--duration", type=float, default=12.0, help="seconds per generated log")
    ap.add_argument("--llm", choices=("fake", "none"), default="fake")
    ap.add_argument("--latency", type=float, default=0.2, help="fake LLM seconds per answer")
    ap.add_argument("--concurrency", type=int, default=4, help="llm.concurrency (global on Ray)")
    ap.add_argument("--detectors", default="embedding")
    ap.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray cluster")
    ap.add_argument("--json-out", type=Path, default=None)
    ap.add_argument(
        "--driver-cpu",
        action="store_true",
        help="instead: the driver's CPU seconds for --n-logs logs and for the same logs 5x as "
        "long (nominal logs kept short), tasks writing the outputs vs the driver replaying them",
    )
    ap.add_argument(
        "--windows",
        action="store_true",
        help="instead: --n-logs logs plus one 10x as long, local vs Ray with window_s = "
        "--duration (only the long log is split); the tables must be equal frame for frame",
    )
    args = ap.parse_args(argv)
    if args.driver_cpu:
        return driver_cpu(args)
    if args.windows:
        return split_long_log(args)

    from logscan._io import atomic_write_text

    work = Path(tempfile.mkdtemp(prefix="logscan-bench-ray-"))
    root = (
        args.logs.resolve() if args.logs else make_tree(work / "logs", args.n_logs, args.duration)
    )
    server, llm = _llm_overrides(args)
    overrides: dict[str, Any] = {
        "scan.detectors": [d for d in args.detectors.split(",") if d],
        **llm,
    }
    rows: dict[str, dict[str, Any]] = {}
    try:
        for mode in ("local", "ray"):
            cache = work / f"cache-{mode}" / "cache.sqlite"
            for phase in ("cold", "warm"):
                ov = {**overrides, "scan.cache": str(cache)}
                if server is not None:
                    server.reset()
                res = run_child(mode, root, work / f"run-{mode}-{phase}", ov, args.workers)
                if server is not None:
                    res["server_max_inflight"] = server.max_inflight
                    res["server_requests"] = len(server.chat_requests)
                rows[f"{mode}/{phase}"] = res
                ex = res.get("executor") or {}
                split = ""
                if ex:
                    tasks = sorted(ex["task_s"].values())
                    split = (
                        f"  [fit {ex['fit_s']:.1f} s, compute {ex['compute_s'] - ex['fit_s']:.1f} s, "
                        f"assemble {res['scan_s'] - ex['compute_s']:.1f} s; median task "
                        f"{tasks[len(tasks) // 2]:.2f} s, slowest {tasks[-1]:.2f} s]"
                    )
                print(
                    f"{mode:5s} {phase}: scan {res['scan_s']:7.2f} s  process {res['process_s']:7.2f} s  "
                    f"frames {res['summary']['frames']}  det {res['summary']['detector_computations']}  "
                    f"llm {res['summary']['llm_requests']}{split}",
                    flush=True,
                )
    finally:
        if server is not None:
            server.stop()
    ratio = {p: rows[f"ray/{p}"]["scan_s"] / rows[f"local/{p}"]["scan_s"] for p in ("cold", "warm")}
    print(
        f"ray/local wall ratio: cold {ratio['cold']:.2f}  warm {ratio['warm']:.2f}  (<1 = Ray faster)"
    )
    print(
        f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}. On one small machine "
        "this measures Ray's overhead (cluster start, one torch import + model load per worker, "
        "the driver's assembly pass), not scaling: two workers share the same cores the local "
        "executor already uses."
    )
    report = {
        "root": str(root),
        "cpus": os.cpu_count(),
        "loadavg_1m": os.getloadavg()[0],
        "workers": args.workers,
        "llm": args.llm,
        "latency_s": args.latency if args.llm == "fake" else None,
        "ratio_ray_over_local": ratio,
        "runs": rows,
    }
    if args.json_out:
        atomic_write_text(args.json_out, json.dumps(report, indent=2, default=str))
    return 0


def _llm_overrides(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The fake LLM server (started) and its config, or none (``--llm none``)."""
    if args.llm != "fake":
        return None, {"llm.backend": "none"}
    sys.path.insert(0, str(REPO / "tests" / "llm"))
    from fakeserver import FakeLLMServer

    server = FakeLLMServer(latency_s=args.latency).start()
    return server, {
        "llm.backend": "openai",
        "llm.openai.base_url": server.base_url,
        "llm.openai.model": "fake-llm",
        "llm.concurrency": args.concurrency,
    }


def split_long_log(args: argparse.Namespace) -> int:
    """One log 10x as long as the others: split into windows on Ray, equal to local."""
    import pandas as pd

    from logscan_samplegen.generate import generate_log
    from logscan_samplegen.scenarios import SAMPLE_SET

    work = Path(tempfile.mkdtemp(prefix="logscan-bench-ray-win-"))
    root = make_tree(work / "logs", args.n_logs, args.duration)
    spec = next(s for s in SAMPLE_SET if s.name.startswith("drive/"))
    generate_log(
        dataclasses.replace(spec, name="drive/long_10x", duration_s=10 * args.duration), root
    )
    server, llm = _llm_overrides(args)
    overrides = {"scan.detectors": [d for d in args.detectors.split(",") if d], **llm}
    print(f"# {args.n_logs} logs of {args.duration:g} s and one of {10 * args.duration:g} s; "
          f"window_s {args.duration:g}; {args.workers} workers; llm {args.llm}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")  # fmt: skip
    res: dict[str, Any] = {}
    try:
        for mode in ("local", "ray"):
            ov = {**overrides, "scan.cache": str(work / f"cache-{mode}" / "c.sqlite")}
            if server is not None:
                server.reset()
            res[mode] = run_child(
                mode, root, work / f"run-{mode}", ov, args.workers, window_s=args.duration
            )
            s = res[mode]["summary"]
            print(f"{mode:5s}: scan {res[mode]['scan_s']:6.1f} s, {s['frames']} frames, "
                  f"{s['detector_computations']} detector computations, "
                  f"{s['llm_requests']} LLM requests", flush=True)  # fmt: skip
    finally:
        if server is not None:
            server.stop()
    ex = res["ray"]["executor"]
    win = ex["windows"]
    long_task = next(v for k, v in ex["task_s"].items() if "long_10x" in k)
    others = sorted(v for k, v in ex["task_s"].items() if "long_10x" not in k)
    print(f"windows: {win['tasks']} tasks over {win['logs_split']} log(s), "
          f"{win['detector_computations']} detector computations, {win['llm_requests']} LLM "
          f"requests; the long log's own task {long_task:.2f} s (the others: median "
          f"{others[len(others) // 2]:.2f} s)")  # fmt: skip
    a = pd.read_parquet(work / "run-local" / "results.parquet")
    b = pd.read_parquet(work / "run-ray" / "results.parquet")
    cols = [c for c in a.columns if c != "llm_cached" and not c.startswith("score_")]
    same = len(a) == len(b) and a[cols].equals(b[cols])
    scores = [c for c in a.columns if c.startswith("score_")]
    close = same and all(
        ((a[c] - b[c]).abs().fillna(0) <= 1e-6 * a[c].abs().fillna(0) + 1e-7).all() for c in scores
    )
    ia = pd.read_parquet(work / "run-local" / "intervals.parquet")
    ib = pd.read_parquet(work / "run-ray" / "intervals.parquet")
    print(f"results local vs Ray: {len(a)} vs {len(b)} rows, every column but llm_cached "
          f"{'equal' if same else 'DIFFERENT'}, scores {'within 1e-6' if close else 'DIFFERENT'}; "
          f"intervals {'equal' if ia.equals(ib) else 'DIFFERENT'}")  # fmt: skip
    return 0 if same and close and ia.equals(ib) else 1


def driver_cpu(args: argparse.Namespace) -> int:
    """Driver CPU seconds (its own process, not the Ray workers) vs log length."""
    work = Path(tempfile.mkdtemp(prefix="logscan-bench-ray-cpu-"))
    overrides: dict[str, Any] = {
        "scan.detectors": [d for d in args.detectors.split(",") if d],
        "llm.backend": "none",
    }
    print(
        f"# {args.n_logs} logs of {args.duration:g} s and of {5 * args.duration:g} s; "
        f"{args.workers} workers; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    cpu: dict[tuple[str, int], float] = {}
    for k in (1, 5):
        root = make_tree(work / f"logs-{k}x", args.n_logs, k * args.duration, args.duration)
        for outputs in ("workers", "driver"):
            ov = {**overrides, "scan.cache": str(work / f"cache-{k}-{outputs}" / "c.sqlite")}
            res = run_child("ray", root, work / f"run-{k}-{outputs}", ov, args.workers, outputs)
            cpu[(outputs, k)] = res["driver_cpu_s"]
            ex = res["executor"]
            print(
                f"{k}x logs, outputs by {outputs:7s}: driver CPU {res['driver_cpu_s']:6.2f} s, "
                f"wall {res['scan_s']:6.2f} s, {res['summary']['frames']} frames, "
                f"driver replayed {ex['replayed_logs']} logs",
                flush=True,
            )
    for outputs in ("workers", "driver"):
        r = cpu[(outputs, 5)] / cpu[(outputs, 1)]
        print(f"driver CPU 5x/1x, outputs by {outputs}: {r:.2f}x (target <= 1.2x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
