"""Benchmark ``logscan scan``: cold scan vs incremental rescans, and peak memory vs log length.

    python bench/scan.py [--root sample_logs] [--llm none|local] [--detectors embedding,mahalanobis]
                         [--no-memory | --memory-only] [--profile ROOT] [--backbone]
                         [--baseline SRC]

1. Cold scan of the tree (fresh cache, fresh run directory), then, whole-process,
   each in its own process:
   * a warm rescan of the unchanged tree into the same run directory: every log
     is reused from its per-log part without being opened (target >= 50x faster
     than the cold scan); its tables must equal the cold scan's;
   * one log touched (mtime changed): exactly that log is rescanned
     (``run.json["incremental"]`` counters), the tables still equal;
   * for reference, a rescan into a *new* run directory with the warm cache (what
     the result cache alone gives: every log opened and decoded again).
   Wall and CPU seconds are printed (the machine is shared: CPU seconds and the
   ratios are the comparable numbers), with the load average.
2. ``--profile ROOT`` instead: the stage profile of one in-process cold scan of
   ROOT (exclusive seconds per stage: open/read, decode, describe, backbone,
   detectors, fitting, llm, each sink; see ``bench/_stages.py``) and frames/s.
3. Peak memory (max RSS of the scanning process) for one drive log and for the
   same log made 10x as long (its messages repeated with shifted timestamps):
   the ratio shows whether memory grows with log length (streaming means it
   should stay near 1x). ``--no-memory`` skips it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def scan_cmd(root: Path, out: Path, cache: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "logscan.cli", "scan", str(root), "--out", str(out),
            "--cache", str(cache), "--json", *extra]  # fmt: skip


def _children_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_scan(
    root: Path, out: Path, cache: Path, extra: list[str], source: Path | None = None
) -> tuple[float, float, dict]:
    """Wall seconds, CPU seconds and the ``--json`` summary of one whole-process scan
    (of the logscan in ``source``, a checkout of another revision, when given)."""
    cmd = scan_cmd(root.resolve(), out.resolve(), cache.resolve(), extra)
    env = None if source is None else {**os.environ, "PYTHONPATH": str(source.resolve())}
    # Run from the source's own folder: `python -m` puts the working directory first on
    # sys.path, so run from this checkout a baseline's PYTHONPATH would be shadowed by the
    # logscan beside it (the baselines measured before this fix ran the current code).
    cwd = ROOT if source is None else source.resolve()
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        sys.exit(f"scan failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return wall, _children_cpu() - c0, json.loads(proc.stdout)


def _canonical(run: Path) -> tuple[Any, Any]:
    """The run's tables with each interval named by where it is, not by its number: reused
    logs keep their interval ids, a rescanned log's get the next free ones (a cold scan
    numbers them in log order), so only the numbering may differ."""
    import pandas as pd

    results, intervals = (
        pd.read_parquet(run / "results.parquet"),
        pd.read_parquet(run / "intervals.parquet"),
    )
    where = {
        int(r.id): f"{r.log}|{r.topic}|{r.start_ns}" for r in intervals.itertuples(index=False)
    }
    results["interval_id"] = [None if pd.isna(v) else where[int(v)] for v in results["interval_id"]]
    intervals = intervals.assign(id=[where[int(v)] for v in intervals["id"]])
    return results, intervals.sort_values("id").reset_index(drop=True)


def same_tables(a: Path, b: Path) -> str:
    """ "equal" when two run directories hold the same results and intervals (interval ids
    compared by where the interval is), else what differs."""
    import pandas as pd

    for name, x, y in zip(("results", "intervals"), _canonical(a), _canonical(b), strict=True):
        try:
            pd.testing.assert_frame_equal(x, y)
        except AssertionError as err:
            return f"{name} differ: {' '.join(str(err).split())[:200]}"
    return "equal"


def incremental(root: Path, tmp: Path, extra: list[str], baseline: Path | None = None) -> None:
    """Cold scan, warm rescan of the same run, one log touched, and a fresh run on a warm cache;
    with ``baseline`` (a checkout of an earlier revision) first that revision's cold scan."""
    cache = tmp / "cache" / "cache.sqlite"
    run = tmp / "run"
    root = Path(shutil.copytree(root, tmp / "tree"))  # touched below: a copy, never the samples
    if baseline is not None:
        which = subprocess.run(
            [sys.executable, "-c", "import logscan; print(logscan.__file__)"],
            capture_output=True, text=True, check=True, cwd=baseline.resolve(),
            env={**os.environ, "PYTHONPATH": str(baseline.resolve())},
        ).stdout.strip()  # fmt: skip
        print(f"baseline logscan     : {which}")
        if not Path(which).resolve().is_relative_to(baseline.resolve()):
            sys.exit(f"the baseline would run {which}, not the checkout {baseline}")
        b_cold, b_cpu, b = run_scan(
            root, tmp / "run-base", tmp / "base-cache.sqlite", extra, source=baseline
        )
        print(
            f"baseline cold scan   : {b_cold:7.1f} s wall {b_cpu:7.1f} s cpu  ({b['frames']} frames, "
            f"{b['frames'] / b_cold:.1f} frames/s; {baseline})"
        )
    cold, cold_cpu, s1 = run_scan(root, run, cache, extra)
    shutil.copytree(run, tmp / "run-cold", ignore=shutil.ignore_patterns("parts"))
    warm, warm_cpu, s2 = run_scan(root, run, cache, extra)
    print(
        f"cold scan            : {cold:7.1f} s wall {cold_cpu:7.1f} s cpu  ({s1['frames']} frames, "
        f"{s1['logs']} logs, {s1['detector_computations']} detector computations, "
        f"{s1['llm_requests']} LLM requests; {s1['frames'] / cold:.1f} frames/s)"
    )
    if baseline is not None:
        print(
            f"cold vs baseline     : {b_cold / cold:7.1f}x wall {b_cpu / cold_cpu:7.1f}x cpu, "
            f"frames/s {s1['frames'] / cold / (b['frames'] / b_cold):.2f}x (target >= 2x)"
        )
    print(
        f"warm rescan, same run: {warm:7.1f} s wall {warm_cpu:7.1f} s cpu  (logs reused "
        f"{s2['logs_reused']}, rescanned {s2['logs_rescanned']}; tables vs cold: "
        f"{same_tables(tmp / 'run-cold', run)})"
    )
    print(
        f"ratio cold/warm      : {cold / warm:7.1f}x wall {cold_cpu / warm_cpu:7.1f}x cpu "
        f"(target >= 50x)"
    )
    from logscan.logs import find_logs

    touched = next(p for p in find_logs(root) if "nominal" not in p.relative_to(root).parts)
    st = touched.stat()
    os.utime(touched, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    t1, c1, _ = run_scan(root, run, cache, extra)
    counters = json.loads((run / "run.json").read_text())["incremental"]
    print(
        f"one log touched      : {t1:7.1f} s wall {c1:7.1f} s cpu  ({touched.name}: logs rescanned "
        f"{counters['logs_rescanned']}, reused {counters['logs_reused']}, removed "
        f"{counters['logs_removed']}; tables vs cold: {same_tables(tmp / 'run-cold', run)})"
    )
    fresh, fresh_cpu, _ = run_scan(root, tmp / "run-new", cache, extra)
    print(
        f"new run, warm cache  : {fresh:7.1f} s wall {fresh_cpu:7.1f} s cpu  "
        f"({cold / fresh:.1f}x faster than cold: the result cache alone)"
    )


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
    ap.add_argument("--no-memory", action="store_true", help="skip the peak-RSS measurement")
    ap.add_argument(
        "--memory-only", action="store_true", help="only the peak-RSS measurement (step 3)"
    )
    ap.add_argument(
        "--repeat", type=int, default=3, help="peak-RSS scans per length (median; default 3)"
    )
    ap.add_argument(
        "--baseline",
        type=Path,
        default=None,
        metavar="SRC",
        help="a checkout of an earlier revision (git worktree add SRC REV): its cold scan "
        "first, run with this Python and SRC on PYTHONPATH",
    )
    ap.add_argument(
        "--profile",
        type=Path,
        default=None,
        metavar="ROOT",
        help="only print the stage profile of an in-process cold scan of ROOT",
    )
    ap.add_argument(
        "--backbone",
        action="store_true",
        help="only measure the backbone options (bench/_backbone.py)",
    )
    args = ap.parse_args()
    if args.backbone:
        sys.path.insert(0, str(Path(__file__).parent))
        from _backbone import measure_backbone

        measure_backbone()
        return
    extra = ["--llm", args.llm] + (["--detectors", args.detectors] if args.detectors else [])

    if args.profile is not None:
        sys.path.insert(0, str(Path(__file__).parent))
        from _stages import profile_scan

        overrides: dict[str, object] = {"llm.backend": args.llm}
        if args.detectors:
            overrides["scan.detectors"] = args.detectors.split(",")
        with tempfile.TemporaryDirectory(prefix="logscan-profile-") as tmpd:
            print(f"# load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
            profile_scan(args.profile, Path(tmpd) / "run", Path(tmpd) / "cache.sqlite", overrides)
        return

    with tempfile.TemporaryDirectory(prefix="logscan-bench-") as tmpd:
        tmp = Path(tmpd)
        load = os.getloadavg()
        print(
            f"# scan of {args.root} (llm={args.llm}, detectors={args.detectors or 'profile default'}"
            f"); load average {load[0]:.2f} {load[1]:.2f} on {os.cpu_count()} cpus"
        )
        if not args.memory_only:
            incremental(args.root, tmp, extra, args.baseline)
        if args.no_memory:
            return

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
        runs: dict[str, list[tuple[int, float]]] = {"1x": [], "10x": []}
        for k in range(args.repeat):  # alternated, so a slow spell hits both lengths
            for name, root in (("1x", one), ("10x", ten)):
                cache_dir = tmp / f"cache-{name}-{k}"
                shutil.copytree(models, cache_dir / "models")
                runs[name].append(
                    peak_rss(root, tmp / f"run-{name}-{k}", cache_dir / "cache.sqlite", mem_extra)
                )
        for name, got in runs.items():
            shown = ", ".join(f"{r} MiB" for r, _ in got)
            print(f"peak RSS {name:3s} log : {shown}")
        (rss1, t1), (rss10, t10) = (
            (statistics.median(r for r, _ in runs[n]), statistics.median(t for _, t in runs[n]))
            for n in ("1x", "10x")
        )
        print(f"median 1x / 10x  : {rss1:.0f} / {rss10:.0f} MiB ({t1:.1f} s / {t10:.1f} s)")
        print(f"ratio 10x/1x     : {rss10 / rss1:7.2f}x (memory), {t10 / t1:.1f}x (time)")


if __name__ == "__main__":
    main()
