"""Seeded mutation fuzzing of every reader: only logscan's own errors, no hang, bounded memory.

The long campaign (>= 50,000 mutants, the outcome table) is ``bench/fuzz.py``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import fuzzlib

MUTANTS = 260  # ~25 s here; every format and every mutation gets covered
TIMEOUT_S = 15.0


def test_fuzz_mutants_of_every_format_raise_only_logscan_errors(tmp_path: Path) -> None:
    results = fuzzlib.run_campaign(tmp_path, MUTANTS, seed=20261216, timeout=TIMEOUT_S)
    failures = [
        f"{m.kind} {m.op}: {outcome}: {detail}"
        for m, outcome, detail, _ in results
        if fuzzlib.is_failure(outcome)
    ]
    assert failures == [], "\n" + "\n".join(failures[:20])
    outcomes = Counter(o for _, o, _, _ in results)
    # the campaign is not vacuous: damage is both survived (with warnings) and rejected
    assert outcomes["LogReadError"] > 10 and outcomes["warned"] > 10 and outcomes["ok"] > 10
    assert {m.kind for m, *_ in results} == set(fuzzlib.make_seeds(tmp_path / "again"))
    assert {m.op for m, *_ in results} >= set(fuzzlib.MUTATIONS) | {"blob", "metadata"}


def test_fuzz_worker_reports_a_hang_as_timeout_and_recovers(tmp_path: Path) -> None:
    good = fuzzlib.make_seeds(tmp_path / "seeds")["mcap-chunked"]
    worker = fuzzlib.Worker()
    try:
        assert worker.run(Path(fuzzlib.HANG), timeout=2.0)[0] == "timeout"
        assert worker.run(good, timeout=TIMEOUT_S)[0] == "ok"
    finally:
        worker.stop()
