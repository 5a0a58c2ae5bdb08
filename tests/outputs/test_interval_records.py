"""Intervals and reasons as JSON records: a part's intervals, read back without pandas."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from outputs_data import make_scan

from logscan.errors import OutputError
from logscan.outputs.interval_records import (
    intervals_from_json,
    intervals_json,
    is_na,
    reasons_from_json,
    reasons_json,
)
from logscan.records import Reason


def test_intervals_json_round_trip() -> None:
    scan = make_scan()
    records = json.loads(json.dumps(intervals_json(scan.intervals)))
    assert intervals_from_json(records) == scan.intervals
    with pytest.raises(OutputError, match="malformed interval"):
        intervals_from_json([{"id": 1}])


def test_reasons_cell_round_trip_and_missing_cells() -> None:
    reasons = (Reason("embedding", "novel: cone", 0.4, 0.1, phrase="cone"),)
    assert reasons_from_json(reasons_json(reasons)) == reasons
    assert reasons_from_json(None) == () and reasons_from_json(float("nan")) == ()
    assert is_na(None) and is_na(float("nan")) and not is_na("") and not is_na(0.0)


def test_reading_records_back_imports_no_pandas() -> None:
    code = (
        "import sys\n"
        "from logscan.outputs.interval_records import intervals_from_json\n"
        "print('pandas' in sys.modules, 'numpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_pandas_na_is_missing_once_pandas_is_loaded() -> None:
    import pandas as pd

    assert is_na(pd.NA) and reasons_from_json(pd.NA) == ()
