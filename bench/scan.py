"""Benchmark ``logscan scan``: first scan vs warm rescan, and peak memory vs log length.

    python bench/scan.py [--root sample_logs] [--llm none|local] [--detectors embedding,mahalanobis]

1. First scan of the tree with a fresh cache, then a rescan of the unchanged
   tree with the warm cache: wall times and their ratio (the rescan should
   recompute nothing; its cost is frame decoding and writing outputs).
2. Peak memory (max RSS of the scanning process) for one drive log and for the
   same log made 10x as long (its messages repeated with shifted timestamps):
   the ratio shows whether memory grows with log length (streaming means it
   should stay near 1x).

Each scan runs in its own process so RSS is measured cleanly.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def scan_cmd(root: Path, out: Path, cache: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "logscan.cli", "scan", str(root), "--out", str(out),
            "--cache", str(cache), "--json", *extra]  # fmt: skip


def run_scan(root: Path, out: Path, cache: Path, extra: list[str]) -> tuple[float, dict]:
    cmd = scan_cmd(root, out, cache, extra)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        sys.exit(f"scan failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return wall, json.loads(proc.stdout)


def peak_rss(root: Path, out: Path, cache: Path, extra: list[str]) -> tuple[int, float]:
    """Max RSS (MiB) and wall time of one scan in a child process (wait4 accounting)."""
    import os

    cmd = scan_cmd(root, out, cache, extra)
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # child
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.execv(sys.executable, cmd)
    _, status, usage = os.wait4(pid, 0)
    if os.waitstatus_to_exitcode(status) not in (0, 1):
        sys.exit(f"scan of {root} failed")
    return usage.ru_maxrss // 1024, time.perf_counter() - t0


def make_long_log(src: Path, dst: Path, times: int) -> None:
    """Write ``src`` (an MCAP) repeated ``times`` times back to back."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        span = (
            summary.statistics.message_end_time
            - summary.statistics.message_start_time
            + 100_000_000
        )
        messages = list(reader.iter_messages())
        profile = reader.get_header().profile
    with open(dst, "wb") as out:
        w = Writer(out)
        w.start(profile=profile, library="logscan-bench")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for sid, schema in summary.schemas.items():
            schema_ids[sid] = w.register_schema(schema.name, schema.encoding, schema.data)
        for cid, ch in summary.channels.items():
            channel_ids[cid] = w.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), ch.metadata
            )
        for k in range(times):
            for _schema, channel, msg in messages:
                t = msg.log_time + k * span
                w.add_message(
                    channel_ids[channel.id], t, msg.data, msg.publish_time + k * span, msg.sequence
                )
        w.finish()


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--root", type=Path, default=ROOT / "sample_logs")
    ap.add_argument(
        "--llm", default="none", help="LLM backend for the scans (default none: detectors only)"
    )
    ap.add_argument(
        "--detectors", default="", help="comma-separated detectors (default: the profiles' own)"
    )
    ap.add_argument(
        "--long-log", type=Path, default=ROOT / "sample_logs/drive/nominal_stop_sign_01.mcap"
    )
    args = ap.parse_args()
    extra = ["--llm", args.llm] + (["--detectors", args.detectors] if args.detectors else [])

    with tempfile.TemporaryDirectory(prefix="logscan-bench-") as tmpd:
        tmp = Path(tmpd)
        cache = tmp / "cache" / "cache.sqlite"
        print(
            f"# scan of {args.root} (llm={args.llm}, detectors={args.detectors or 'profile default'})"
        )
        cold, s1 = run_scan(args.root, tmp / "run1", cache, extra)
        warm, s2 = run_scan(args.root, tmp / "run2", cache, extra)
        print(
            f"first scan       : {cold:7.1f} s  ({s1['frames']} frames, {s1['detector_computations']} detector computations, {s1['llm_requests']} LLM requests)"
        )
        print(
            f"warm rescan      : {warm:7.1f} s  ({s2['detector_computations']} detector computations, {s2['llm_requests']} LLM requests)"
        )
        print(f"ratio first/warm : {cold / warm:7.1f}x")

        # Memory vs length: one log, then the same log 10x as long. Both scans compute
        # every stage (each gets a fresh result cache) but share the fitted models, so
        # only the scan itself is measured.
        one = tmp / "len1"
        ten = tmp / "len10"
        one.mkdir()
        ten.mkdir()
        shutil.copy(args.long_log, one / "drive.mcap")
        make_long_log(args.long_log, ten / "drive.mcap", 10)
        mem_extra = [*extra, "--nominal", str(args.root / "nominal")]
        models = tmp / "fit" / "models"
        peak_rss(one, tmp / "warmup", tmp / "fit" / "cache.sqlite", mem_extra)  # fit once
        measured = {}
        for name, root in (("1x", one), ("10x", ten)):
            cache_dir = tmp / f"cache-{name}"
            shutil.copytree(models, cache_dir / "models")
            measured[name] = peak_rss(
                root, tmp / f"run-{name}", cache_dir / "cache.sqlite", mem_extra
            )
        (rss1, t1), (rss10, t10) = measured["1x"], measured["10x"]
        print(f"peak RSS 1x log  : {rss1:7d} MiB  ({t1:.1f} s)")
        print(f"peak RSS 10x log : {rss10:7d} MiB  ({t10:.1f} s)")
        print(f"ratio 10x/1x     : {rss10 / rss1:7.2f}x (memory), {t10 / t1:.1f}x (time)")


if __name__ == "__main__":
    main()
