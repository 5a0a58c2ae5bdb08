"""Fuzz campaign: read many mutated logs of every format and print the outcome table.

Seeds are small real logs of every format logscan reads; each mutant is one
seed with one damage (see tests/logs/fuzzlib.py). Every mutant is read in a
worker process bounded by RLIMIT_AS and killed after ``--timeout`` seconds.
A good run has zeros in the ``foreign:*``, ``bad-message``, ``timeout`` and
``crashed`` columns: logscan either reads a damaged log (``ok``/``warned``) or
rejects it with its own one-line error naming the file.

    nice -n 10 python bench/fuzz.py [--mutants 50000] [--seed 1] [--timeout 20]
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "logs"))

import fuzzlib


def report(
    results: list[tuple[fuzzlib.Mutant, str, str, float]], wall: float, args: argparse.Namespace
) -> str:
    """The outcome tables (per mutation, per format) with the run's size and limits."""
    head = (
        f"{len(results)} mutants, seed {args.seed}, {wall:.0f} s "
        f"({1000 * wall / max(1, len(results)):.1f} ms each), timeout {args.timeout:g} s, "
        f"RLIMIT_AS {fuzzlib.MEMORY_LIMIT >> 20} MiB, {args.workers} worker(s)"
    )
    return "\n\n".join([head, fuzzlib.table(results, "op"), fuzzlib.table(results, "kind")])


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutants", type=int, default=50_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds per mutant")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=1, help="worker processes in parallel")
    ap.add_argument("--keep", action="store_true", help="keep every mutant, not only failures")
    ap.add_argument(
        "--checkpoint", type=Path, default=None, help="rewrite the tables here every 1000 mutants"
    )
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, _interrupt)
    with tempfile.TemporaryDirectory(prefix="logscan-fuzz-") as tmp:
        work = args.workdir or Path(tmp)
        t0 = time.perf_counter()
        results: list[tuple[fuzzlib.Mutant, str, str, float]] = []

        def progress(done: list[tuple[fuzzlib.Mutant, str, str, float]]) -> None:
            if args.checkpoint is not None and len(done) % 1000 == 0:
                args.checkpoint.write_text(report(done, time.perf_counter() - t0, args) + "\n")

        try:
            fuzzlib.run_campaign(
                work,
                args.mutants,
                args.seed,
                args.timeout,
                args.keep,
                results,
                progress,
                args.workers,
            )
        except KeyboardInterrupt:
            print(f"interrupted after {len(results)} of {args.mutants} mutants")
        if not results:
            return 1
        print(report(results, time.perf_counter() - t0, args))
        slowest = max(results, key=lambda r: r[3])
        print(f"\nslowest mutant: {slowest[3]:.2f} s ({slowest[0].kind}, {slowest[0].op})")
        failures = [r for r in results if fuzzlib.is_failure(r[1])]
        kinds = Counter((r[1], r[2].split(":")[0]) for r in failures)
        if failures:
            print(f"\n{len(failures)} failures; by outcome and place:")
            for (outcome, where), n in kinds.most_common(30):
                print(f"  {n:6d}  {outcome}  {where}")
            for m, outcome, detail, _ in failures[:10]:
                print(f"  e.g. {m.kind} {m.op} {m.path.name}: {outcome}: {detail}")
            if args.workdir is None:
                print("  (rerun with --workdir DIR to keep the failing mutants)")
        return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
