"""A small tree of sample drives for the search tests, and how they scan it.

Two drives with a traffic light carried on a truck (the same scenario), two nominal drives,
and three nominal logs the embedding detector is fitted on.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from typer.testing import CliRunner

from logscan.cli import app

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
SCENARIO = ("drive/anomalous_traffic_light_01.mcap", "drive/anomalous_traffic_light_02.mcap")
NOMINAL_LOGS = ("drive/nominal_traffic_light_01.mcap", "drive/nominal_stop_sign_01.mcap")
FIT_ON = ("drive_stop_sign_01.mcap", "drive_traffic_light_01.mcap", "drive_stop_sign_03.bag")


def make_tree(root: Path, logs: tuple[str, ...] = SCENARIO + NOMINAL_LOGS) -> Path:
    for log in logs:
        (root / log).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SAMPLES / log, root / log)
    (root / "nominal").mkdir(parents=True, exist_ok=True)
    for name in FIT_ON:
        shutil.copy(SAMPLES / "nominal" / name, root / "nominal" / name)
    return root


def scan(tree: Path, run: Path, cache: Path) -> dict:
    """``logscan scan`` (embedding detector only, no LLM) into ``run``; its JSON summary."""
    res = CliRunner().invoke(
        app,
        ["scan", str(tree), "--out", str(run), "--cache", str(cache), "--detectors", "embedding", "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout[res.stdout.index("{") :])
