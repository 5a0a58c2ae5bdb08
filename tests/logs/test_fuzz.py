"""Seeded mutation fuzzing of every reader: only logscan's own errors, no hang, bounded memory.

The long campaign (>= 50,000 mutants, the outcome table) is ``bench/fuzz.py``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import fuzzlib

MUTANTS = 200  # ~20 s here; every format and every mutation gets covered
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


def test_fuzz_cli_info_and_frames_on_mutants_print_only_one_line_problems(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from logscan.cli import app

    runner = CliRunner()
    seeds = fuzzlib.make_seeds(tmp_path / "seeds")
    out = tmp_path / "m"
    out.mkdir()
    codes: Counter[int] = Counter()
    for m in fuzzlib.mutants(seeds, out, 24, seed=11):
        for args in (["info", str(m.path)], ["frames", str(m.path), "--out", str(tmp_path / "f")]):
            res = runner.invoke(app, args)
            where = f"{m.kind} {m.op} {args[0]}"
            assert isinstance(res.exception, SystemExit | None), f"{where}: {res.exception!r}"
            assert res.exit_code in (0, 1), where
            lines = res.stderr.splitlines()
            assert all(ln.startswith(("error:", "warning:")) for ln in lines), f"{where}: {lines}"
            assert all(m.path.name in ln for ln in lines), f"{where}: {lines}"
            codes[res.exit_code] += 1
    assert codes[0] > 5 and codes[1] > 5
