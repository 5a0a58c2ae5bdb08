"""Triage at fleet scale: review cost of a long drive before and after one verdict per false cause.

    python bench/triage.py [--minutes 10] [--out /tmp/logscan-triage]

Generates (with ``tools/evalgen``'s renderer and writer, fixed seeds) the four short
ordinary fitting drives of the evaluation corpus and one long drive through the same
kind of street, in which two ordinary objects absent from the fitting drives recur (a
parking meter by the kerb about every 50 s, a mailbox on the sidewalk about every 70 s)
and two real events happen (a cow on the road, a speed-limit sign carried on a van).
It scans the long drive fitted on the short ones (the embedding detector, which the
fused flag is made of by default), then prints, per hour of log:

* flagged intervals, causes, false intervals, false causes and TPR (the events found);
* the same after accepting the top false cause once (``logscan review --accept-cause``)
  and rescanning without a flag (verdicts teach by default);
* the same after one verdict per remaining false cause.

Targets (issue "triage at fleet scale"): the false intervals collapse into <= 3 causes;
after one verdict per false cause, 0 false intervals and TPR unchanged.
"""

from __future__ import annotations

import argparse
import random
import shutil
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools" / "evalgen"))

import importlib  # noqa: E402

from logscan_evalgen.kinds import ANOMALIES, CARRIED, FIT_KINDS, UNSEEN_BENIGN  # noqa: E402
from logscan_evalgen.world import Drive, Placed, drives  # noqa: E402

#: The corpus writer (the package's ``generate`` attribute is its entry function).
gen = importlib.import_module("logscan_evalgen.generate")


def long_drive(minutes: float, seed: int = 900) -> Drive:
    """Ordinary street objects, two recurring unseen ordinary ones, two events."""
    rnd = random.Random(seed)
    dur = 60.0 * minutes
    objs: list[Placed] = []
    verge = {k: v for k, v in FIT_KINDS.items() if v.placement != "lane"}
    t, track = 0.0, 1
    while t < dur - 2.0:  # the fitting drives' roadside classes, no traffic in the lane
        kind = verge[rnd.choice(sorted(verge))]
        objs.append(Placed(kind, t, min(dur, t + rnd.uniform(3.0, 6.0)), rnd.choice((-1.0, 1.0)), str(track)))  # fmt: skip
        track += 1
        t += rnd.uniform(0.8, 1.8)
    for label, every, side in (("parking meter", 50.0, 1.0), ("mailbox", 70.0, -1.0)):
        t = rnd.uniform(5.0, every)
        while t < dur - 6.0:
            objs.append(Placed(UNSEEN_BENIGN[label], t, t + 5.0, side, str(track)))
            track += 1
            t += every + rnd.uniform(-5.0, 5.0)
    cow = 0.42 * dur
    objs.append(Placed(ANOMALIES["cow"], cow, cow + 6.0, 0.0, "9001", anomaly=True))
    van = 0.73 * dur
    objs.append(Placed(FIT_KINDS["van"], van, van + 8.0, 0.0, "9002"))
    objs.append(Placed(CARRIED["speed limit sign"], van, van + 8.0, 0.0, "9003", carrier="9002", anomaly=True))  # fmt: skip
    return Drive("drive/town_loop", "eval", "short", "json", seed, dur, tuple(objs), "long drive")


def write_corpus(out: Path, minutes: float) -> tuple[Path, Path, list[tuple[int, int]]]:
    """``fit/`` (the 4 short drives), ``logs/`` (the long one) and its events in log time (ns)."""
    if out.exists():
        shutil.rmtree(out)
    fit_dir, logs_dir = out / "fit", out / "logs"
    for i, d in enumerate(d for d in drives() if d.split == "fit"):
        gen.write_drive(d, fit_dir, i)
    drive = long_drive(minutes)
    index = 10
    gen.write_drive(drive, logs_dir, index)
    base = gen.T0 + index * 100 * 10**9
    events = [(base + int(a * 1e9), base + int(b * 1e9)) for a, b in drive.anomaly_spans]
    return fit_dir, logs_dir, events


def measure(run: Any, events: list[tuple[int, int]]) -> dict[str, Any]:
    from logscan.causes import load_causes
    from logscan.review import load_reviews

    reviews = load_reviews(run.dir)
    iv = run.intervals
    rows = iv.to_dict("records") if len(iv) else []
    hours = sum(float(m.get("duration_s") or 0.0) for m in run.meta["logs"].values()) / 3600.0

    def true(r: dict[str, Any]) -> bool:
        return any(int(r["start_ns"]) <= b and int(r["end_ns"]) >= a for a, b in events)

    from logscan.records import interval_key

    keys = {
        interval_key(r["log"], r["topic"], int(r["start_ns"]), int(r["end_ns"])): r for r in rows
    }
    causes = load_causes(run.meta)
    false_causes = [c for c in causes if not any(true(keys[k]) for k in c.intervals if k in keys)]
    found = sum(
        any(int(r["start_ns"]) <= b and int(r["end_ns"]) >= a for r in rows) for a, b in events
    )
    n_false = sum(not true(r) for r in rows)
    return {
        "hours": hours,
        "intervals": len(rows),
        "causes": len(causes),
        "false_intervals": n_false,
        "false_causes": false_causes,
        "tpr": found / len(events) if events else float("nan"),
        "accepted": sum(r.verdict == "accepted" for r in reviews.values()),
    }


def show(label: str, m: dict[str, Any]) -> None:
    h = m["hours"]
    print(
        f"{label:<34} intervals {m['intervals']:3d} ({m['intervals'] / h:6.1f}/h)  causes {m['causes']:3d} "
        f"({m['causes'] / h:6.1f}/h)  false intervals {m['false_intervals']:3d} ({m['false_intervals'] / h:6.1f}/h) "
        f"in {len(m['false_causes'])} cause(s)  TPR {m['tpr']:.2f}"
    )
    for c in m["false_causes"]:
        print(f"    false cause {c.number}: {c.size} interval(s): “{c.phrase}”")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--out", type=Path, default=Path("/tmp/logscan-triage"))
    args = ap.parse_args()

    import logscan
    from logscan.causes import set_cause_verdict

    t0 = time.perf_counter()
    fit_dir, logs_dir, events = write_corpus(args.out, args.minutes)
    print(f"corpus: 4 fitting drives of 16 s, one drive of {args.minutes:g} min, {len(events)} events "
          f"({time.perf_counter() - t0:.1f} s)")  # fmt: skip
    cfg = {"scan.nominal": str(fit_dir), "scan.detectors": ["embedding"],
           "scan.cache": str(args.out / "cache.sqlite"), "llm.backend": "none"}  # fmt: skip
    run_dir = args.out / "run"

    def scan(label: str) -> dict[str, Any]:
        t = time.perf_counter()
        run = logscan.scan(logs_dir, cfg, out=run_dir)
        m = measure(run, events)
        show(f"{label} ({time.perf_counter() - t:.0f} s)", m)
        s = run.summary
        print(f"    describe computations {s['describe_computations']}, detector computations "
              f"{s['detector_computations']}, logs rescanned {s['logs_rescanned']}")  # fmt: skip
        return m

    before = scan("before verdicts")
    if before["false_causes"]:
        top = before["false_causes"][0]
        set_cause_verdict(run_dir, top.number, "accepted", note="bench: ordinary")
        scan("after the top false cause")
    rounds = 0
    while True:
        now = measure(logscan.Run.load(run_dir), events)
        if not now["false_causes"] or rounds >= 3:
            break
        for c in now["false_causes"]:
            set_cause_verdict(run_dir, c.number, "accepted", note="bench: ordinary")
        scan("after one verdict per false cause")
        rounds += 1
    final = measure(logscan.Run.load(run_dir), events)
    ok_causes = len(before["false_causes"]) <= 3
    ok_after = final["false_intervals"] == 0 and final["tpr"] == before["tpr"]
    print(f"targets: false intervals in <= 3 causes: {'met' if ok_causes else 'NOT met'} "
          f"({len(before['false_causes'])}); after one verdict per false cause 0 false intervals "
          f"and TPR unchanged: {'met' if ok_after else 'NOT met'} ({final['false_intervals']}, "
          f"TPR {before['tpr']:.2f} -> {final['tpr']:.2f}; {rounds} round(s) of verdicts after the first)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
