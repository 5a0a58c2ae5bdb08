"""Compare two logscan run directories: tables, per-log recordings, summary counters.

    python bench/compare_runs.py RUN_A RUN_B [--rtol 0]

* ``results.parquet`` and ``intervals.parquet``: same columns in the same order
  and equal column for column (exactly, or to ``--rtol`` for float columns).
  No column is excluded: nothing in them depends on the wall clock or a run id.
* recordings: matched by log name through ``run.json["rrd"]`` (file names may
  differ: the slug is hashed since the scan redesign) and read back with
  ``rerun.chunk.RrdReader``. Per entity, every non-blueprint row — static flag,
  timeline values and component values — must be equal as a multiset (chunking
  may differ). Excluded, because they differ on every run by design: the
  recording id (store metadata), ``rerun.controls.RowId``, the ``log_time``
  timeline (wall clock at logging) and ``RecordingInfo:start_time``. The
  blueprint store is not compared (its view ids are random UUIDs).
* ``run.json`` summary: every integer counter equal (``wall_s`` excluded).

Prints one line per check and ``SAME`` or ``DIFFERENT``; exit code 0 when the
runs are the same, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

#: Columns of a recording that change on every run by design.
RRD_EXCLUDED = {"rerun.controls.RowId", "log_time", "RecordingInfo:start_time"}
#: Summary fields that change on every run by design.
SUMMARY_EXCLUDED = {"wall_s"}


def _plain(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    if hasattr(value, "isoformat"):
        return str(value)
    return value


def compare_tables(a: Path, b: Path, name: str, rtol: float) -> list[str]:
    """Differences between two parquet tables (empty: equal)."""
    pa, pb = a / name, b / name
    if not pa.is_file() or not pb.is_file():
        return [f"{name}: missing in {'A' if not pa.is_file() else 'B'}"]
    da, db = pd.read_parquet(pa), pd.read_parquet(pb)
    if list(da.columns) != list(db.columns):
        only_a = [c for c in da.columns if c not in db.columns]
        only_b = [c for c in db.columns if c not in da.columns]
        return [f"{name}: columns differ (only in A: {only_a}, only in B: {only_b})"]
    if len(da) != len(db):
        return [f"{name}: {len(da)} rows in A, {len(db)} in B"]
    out = []
    for col in da.columns:
        x, y = da[col], db[col]
        if rtol > 0 and pd.api.types.is_float_dtype(x) and pd.api.types.is_float_dtype(y):
            ok = np.allclose(x.to_numpy(), y.to_numpy(), rtol=rtol, atol=0.0, equal_nan=True)
        else:
            try:
                pd.testing.assert_series_equal(x, y, check_exact=True, check_names=True)
                ok = True
            except AssertionError:
                ok = False
        if not ok:
            bad = [i for i in range(len(x)) if not _same_cell(x.iloc[i], y.iloc[i])]
            first = bad[0] if bad else 0
            out.append(
                f"{name}: column {col!r} differs in {len(bad)} row(s); first row {first}: "
                f"A={x.iloc[first]!r} B={y.iloc[first]!r}"
            )
    return out


def _same_cell(x: Any, y: Any) -> bool:
    if pd.isna(x) is True and pd.isna(y) is True:
        return True
    try:
        return bool(x == y)
    except (TypeError, ValueError):
        return json.dumps(_plain(x), default=str) == json.dumps(_plain(y), default=str)


def recording_rows(path: Path) -> dict[str, Counter[str]]:
    """Per entity, the multiset of its rows (static, timelines, components), as JSON lines."""
    import rerun as rr

    reader = rr.chunk.RrdReader(path)
    (store,) = reader.recordings()
    rows: dict[str, Counter[str]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        cols = [n for n in batch.schema.names if n not in RRD_EXCLUDED]
        values = {n: batch.column(batch.schema.names.index(n)).to_pylist() for n in cols}
        per = rows.setdefault(chunk.entity_path, Counter())
        for i in range(batch.num_rows):
            row = {"static": chunk.is_static, **{n: _plain(values[n][i]) for n in cols}}
            per[json.dumps(row, sort_keys=True, default=str)] += 1
    return rows


def compare_recordings(a: Path, b: Path) -> tuple[list[str], int]:
    """Differences between the runs' recordings, matched by log; and how many were compared."""
    ra = json.loads((a / "run.json").read_text())["rrd"]
    rb = json.loads((b / "run.json").read_text())["rrd"]
    out = []
    if set(ra) != set(rb):
        out.append(
            f"recordings: logs differ (only A: {sorted(set(ra) - set(rb))}, "
            f"only B: {sorted(set(rb) - set(ra))})"
        )
    n = 0
    for log in sorted(set(ra) & set(rb)):
        xa, xb = recording_rows(a / ra[log]), recording_rows(b / rb[log])
        n += 1
        if set(xa) != set(xb):
            out.append(
                f"recording {log}: entities differ (only A: {sorted(set(xa) - set(xb))}, "
                f"only B: {sorted(set(xb) - set(xa))})"
            )
            continue
        for entity in sorted(xa):
            if xa[entity] != xb[entity]:
                missing = sum((xa[entity] - xb[entity]).values())
                extra = sum((xb[entity] - xa[entity]).values())
                example = next(iter((xa[entity] - xb[entity]) or (xb[entity] - xa[entity])))
                out.append(
                    f"recording {log}: {entity}: {missing} row(s) only in A, {extra} only in B "
                    f"(e.g. {example[:200]})"
                )
    return out, n


def compare_summaries(a: Path, b: Path) -> list[str]:
    sa = json.loads((a / "run.json").read_text()).get("summary", {})
    sb = json.loads((b / "run.json").read_text()).get("summary", {})
    out = []
    for key in sorted(set(sa) | set(sb)):
        if key in SUMMARY_EXCLUDED or isinstance(sa.get(key, 0), (list, str)):
            continue
        if sa.get(key) != sb.get(key):
            out.append(f"summary: {key}: A={sa.get(key)!r} B={sb.get(key)!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--rtol", type=float, default=0.0, help="relative tolerance for floats")
    ap.add_argument("--no-rrd", action="store_true", help="skip the recordings")
    args = ap.parse_args(argv)
    problems: list[str] = []
    for name in ("results.parquet", "intervals.parquet"):
        diff = compare_tables(args.a, args.b, name, args.rtol)
        print(f"{name}: {'equal' if not diff else 'DIFFERENT'}")
        problems += diff
    if not args.no_rrd:
        diff, n = compare_recordings(args.a, args.b)
        print(f"recordings: {n} compared, {'equal' if not diff else 'DIFFERENT'}")
        problems += diff
    diff = compare_summaries(args.a, args.b)
    print(f"summary counters: {'equal' if not diff else 'DIFFERENT'}")
    problems += diff
    for line in problems:
        print("  " + line)
    print("SAME" if not problems else "DIFFERENT")
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
