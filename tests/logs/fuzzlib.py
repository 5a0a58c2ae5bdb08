"""Mutation fuzzing of logscan's readers (used by test_fuzz.py and bench/fuzz.py).

Seeds are small real logs of every format (MCAP chunked / unchunked / zstd /
lz4, ROS 1 bag plain / bz2 / lz4, bare db3, ROS 2 folders with sqlite3 and mcap
storage). A mutant is a seed with one damage applied the way files get damaged:
truncation, bit flips, zeroed and 0xFF ranges, corrupted record length fields,
duplicated and dropped chunks, extreme timestamps, corrupted sqlite pages and
message BLOBs, edited ``metadata.yaml``. Each mutant is read (info, every topic's
times, 2 Hz sampling with decode, the first messages decoded) in a worker
process whose address space is bounded by ``RLIMIT_AS``; the parent kills a
worker that takes longer than the timeout. Outcomes: ``ok``, ``warned`` (read
with warnings or corrupt frames), ``LogReadError``/``DecodeError``... (logscan's
own error, one line naming the file), ``bad-message`` (own error, but not one
line naming the file), ``foreign:<Type>`` (anything else escaped), ``timeout``,
``crashed``.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from fuzzmutate import MUTATIONS, Mutant, make_seeds, mutants

HERE = Path(__file__).resolve().parent
MEMORY_LIMIT = 3 << 30  # bytes of address space a worker may map
HANG = "!hang"

# -- running -----------------------------------------------------------------


def exercise(path: Path) -> str:
    """Read one log the way logscan does; return ``ok`` or ``warned`` (errors propagate)."""
    from logscan.errors import DecodeError
    from logscan.logs import SampleStats, open_log, sample_frames

    warned = False
    with open_log(path) as log:
        info = log.info
        warned = bool(info.warnings)
        for topic in info.topics:
            log.message_times(topic.name)
            if topic.role == "camera":
                st = SampleStats()
                for _ in sample_frames(log, topic.name, 2.0, stats=st):
                    pass
                warned = warned or bool(st.corrupt)
        for n, raw in enumerate(log.raw_messages()):
            try:
                log.decode(raw)
            except DecodeError:
                warned = True
            if n >= 50:
                break
    return "warned" if warned else "ok"


def classify(path: Path) -> tuple[str, str]:
    """``(outcome, detail)`` for one mutant, in this process."""
    import traceback

    from logscan.errors import LogscanError

    try:
        return exercise(path), ""
    except LogscanError as err:
        text = str(err)
        if "\n" in text or path.name not in text:
            return "bad-message", text[:300]
        return type(err).__name__, text[:300]
    except Exception as err:  # what the fuzzer is here to find
        frames = traceback.extract_tb(err.__traceback__)
        where = next(
            (
                f"{Path(f.filename).name}:{f.lineno} {f.name}"
                for f in reversed(frames)
                if "logscan" in f.filename
            ),
            "?",
        )
        return f"foreign:{type(err).__name__}", f"{where}: {str(err)[:200]}"


def worker_main() -> None:
    """Read mutant paths from stdin (one per line), answer one JSON line each."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    import logscan.logs  # noqa: F401 - import before the first timing

    sys.stdout.write("ready\n")
    sys.stdout.flush()
    for line in sys.stdin:
        if line.strip() == HANG:  # lets a test check that a hang is caught
            time.sleep(3600)
        outcome, detail = classify(Path(line.strip()))
        sys.stdout.write(json.dumps([outcome, detail]) + "\n")
        sys.stdout.flush()


class Worker:
    """One bounded worker process; restarted after a hang or crash."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen[str] | None = None

    def _start(self) -> subprocess.Popen[str]:
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
        proc = subprocess.Popen(
            [sys.executable, "-c", "import fuzzlib; fuzzlib.worker_main()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
        )
        assert proc.stdout is not None
        if proc.stdout.readline().strip() != "ready":
            raise RuntimeError("fuzz worker failed to start")
        return proc

    def run(self, path: Path, timeout: float) -> tuple[str, str]:
        if self.proc is None or self.proc.poll() is not None:
            self.proc = self._start()
        proc = self.proc
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(f"{path}\n")
        proc.stdin.flush()
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        if not ready:
            self.stop()
            return "timeout", f"no answer in {timeout:g} s"
        line = proc.stdout.readline()
        if not line:
            code = proc.wait()
            self.proc = None
            return "crashed", f"worker exit code {code}"
        outcome, detail = json.loads(line)
        return str(outcome), str(detail)

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


def run_campaign(
    workdir: Path,
    count: int,
    seed: int,
    timeout: float,
    keep: bool = False,
    results: list[tuple[Mutant, str, str, float]] | None = None,
    progress: Callable[[list[tuple[Mutant, str, str, float]]], None] | None = None,
    workers: int = 1,
) -> list[tuple[Mutant, str, str, float]]:
    """Make seeds, then generate, run and delete ``count`` mutants.

    ``workers`` bounded worker processes read mutants in parallel (the set of
    mutants depends only on ``seed``). Results are appended to ``results`` as they
    come, so an interrupted run keeps them; failing mutants stay on disk.
    """
    seeds = make_seeds(workdir / "seeds")
    out = workdir / "mutants"
    out.mkdir(parents=True, exist_ok=True)
    results = [] if results is None else results
    source = mutants(seeds, out, count, seed)
    lock = threading.Lock()
    stop = threading.Event()

    def drive(worker: Worker) -> None:
        try:
            while not stop.is_set():
                with lock:
                    m = next(source, None)
                if m is None:
                    return
                t0 = time.perf_counter()
                outcome, detail = worker.run(m.path, timeout)
                if not keep and not is_failure(outcome):
                    if m.path.is_dir():
                        shutil.rmtree(m.path)
                    else:
                        m.path.unlink()
                with lock:
                    results.append((m, outcome, detail, time.perf_counter() - t0))
                    if progress is not None:
                        progress(results)
        finally:
            worker.stop()

    threads = [
        threading.Thread(target=drive, args=(Worker(),), daemon=True) for _ in range(workers)
    ]
    for t in threads:
        t.start()
    try:
        for t in threads:
            while t.is_alive():
                t.join(0.5)
    finally:
        stop.set()
        for t in threads:
            t.join()
    return results


def is_failure(outcome: str) -> bool:
    return outcome.startswith(("foreign", "timeout", "crashed", "bad-message"))


def table(results: list[tuple[Mutant, str, str, float]], by: str = "op") -> str:
    """Outcome counts per mutation (``by="op"``) or per format (``by="kind"``) as text."""
    counts: dict[str, Counter[str]] = {}
    for m, outcome, _, _ in results:
        counts.setdefault(getattr(m, by), Counter())[outcome] += 1
    cols = sorted({o for c in counts.values() for o in c}, key=lambda o: (is_failure(o), o))
    width = max([len(by), *(len(k) for k in counts)]) + 2
    head = by.ljust(width) + "".join(c.rjust(max(8, len(c) + 2)) for c in cols) + "   total"
    lines = [head]
    for key in sorted(counts):
        c = counts[key]
        lines.append(
            key.ljust(width)
            + "".join(str(c[o]).rjust(max(8, len(o) + 2)) for o in cols)
            + str(sum(c.values())).rjust(8)
        )
    total = Counter(o for _, o, _, _ in results)
    lines.append(
        "total".ljust(width)
        + "".join(str(total[o]).rjust(max(8, len(o) + 2)) for o in cols)
        + str(len(results)).rjust(8)
    )
    return "\n".join(lines)


__all__ = [
    "HANG",
    "MEMORY_LIMIT",
    "MUTATIONS",
    "Mutant",
    "Worker",
    "classify",
    "exercise",
    "is_failure",
    "make_seeds",
    "mutants",
    "run_campaign",
    "table",
]
