"""Benchmark: whole-process start-up of ``logscan --help`` and ``logscan info`` on a small MCAP.

Each command runs as a fresh process (``python -m logscan.cli ...``), ``--repeat``
times, interleaved with two baselines measured in the same run:

* ``python -c pass``: the interpreter floor (site, the editable install finder);
* ``python -c "import pandas, logscan.pipeline.log_scan, logscan.outputs.html"``: the scan
  stack (pandas, pyarrow, numpy, the stages, the report), what every command paid before
  the CLI imported its command modules lazily (``import logscan.pipeline`` itself is light
  now: it loads what scans a log on first use).

It prints the median wall time of each, the ratio to both baselines, the targets
(``--help`` <= 0.35 s, ``info`` <= 0.6 s wall on the 2-core dev machine), the CPU
seconds beside the wall ones and the load average (the machine is shared: compare
ratios and CPU seconds, not wall seconds, across runs), and
which heavy modules each command imported.

    python bench/cli.py [--log sample_logs/drive/strange_object_01.mcap] [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LOG = ROOT / "sample_logs" / "drive" / "strange_object_01.mcap"
HEAVY = (
    "torch",
    "transformers",
    "pandas",
    "pyarrow",
    "logscan.pipeline",
    "logscan.detectors",
    "rerun",
    "onnxruntime",
    "sklearn",
    "scipy",
    "cv2",
    "numpy",
    "rosbags",
)
TARGETS = {"--help": 0.35, "info": 0.6}
EAGER = "import pandas, logscan.pipeline.log_scan, logscan.outputs.html"

#: Runs the CLI in-process like ``python -m logscan.cli`` and prints, at exit, the heavy
#: modules that were imported (a separate run from the timed ones).
_PROBE = """
import atexit, json, runpy, sys
heavy = {heavy!r}
atexit.register(lambda: print("MODULES " + json.dumps([m for m in heavy if m in sys.modules]),
                              file=sys.stderr))
sys.argv = ["logscan", *{args!r}]
runpy.run_module("logscan.cli", run_name="__main__", alter_sys=True)
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def wall(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one fresh process, start to exit (output discarded; must exit 0)."""
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(
        argv, cwd=ROOT, env=_env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    return time.perf_counter() - t0, _children_cpu() - c0


def imported(args: list[str]) -> list[str]:
    """The heavy modules ``logscan ARGS`` imports."""
    code = _PROBE.format(heavy=HEAVY, args=args)
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True
    )
    for line in proc.stderr.splitlines():
        if line.startswith("MODULES "):
            return list(json.loads(line[len("MODULES ") :]))
    raise RuntimeError(f"logscan {' '.join(args)}: no module report: {proc.stderr[-500:]}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=DEFAULT_LOG, help="small MCAP for `logscan info`")
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    py = sys.executable
    cases = {
        "python -c pass": [py, "-c", "pass"],
        EAGER: [py, "-c", EAGER],
        "--help": [py, "-m", "logscan.cli", "--help"],
        "info": [py, "-m", "logscan.cli", "info", str(a.log)],
    }
    for argv_ in cases.values():  # warm the page cache and the .pyc files
        wall(argv_)
    times: dict[str, list[float]] = {k: [] for k in cases}
    cpus: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(a.repeat):  # interleaved, so that load changes hit every case alike
        for name, argv_ in cases.items():
            w, c = wall(argv_)
            times[name].append(w)
            cpus[name].append(c)
    med = {k: statistics.median(v) for k, v in times.items()}
    cpu = {k: statistics.median(v) for k, v in cpus.items()}
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} ({os.cpu_count()} cpus)")
    print(f"log: {a.log} ({a.log.stat().st_size / 1e6:.1f} MB), median of {a.repeat} runs")
    floor, eager = med["python -c pass"], med[EAGER]
    print(f"  {'python -c pass':22s} {floor:6.3f} s wall {cpu['python -c pass']:6.3f} s cpu")
    print(
        f"  {'eager import':22s} {eager:6.3f} s wall {cpu[EAGER]:6.3f} s cpu"
        f"   (the baseline: {EAGER})"
    )
    ok = True
    for name in ("--help", "info"):
        t = med[name]
        hit = t <= TARGETS[name]
        ok &= hit
        print(
            f"  logscan {name:14s} {t:6.3f} s wall {cpu[name]:6.3f} s cpu   "
            f"{t / eager:5.2f}x the eager import, "
            f"+{t - floor:.3f} s over the floor; target <= {TARGETS[name]} s: "
            f"{'met' if hit else 'MISSED'}"
        )
    for name, args in (("--help", ["--help"]), ("info", ["info", str(a.log)])):
        print(f"  imports of logscan {name}: {', '.join(imported(args)) or '(none of them)'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
