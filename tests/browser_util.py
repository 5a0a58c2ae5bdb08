"""Headless Chromium (Debian's package) for tests of the HTML report."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless chromium is not installed")


def chromium(url: str, tmp: Path, *extra: str) -> tuple[str, list[str]]:
    """Load ``url`` headless; return stdout (e.g. the dumped DOM) and console/error lines."""
    assert CHROMIUM is not None
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp / 'chromium-profile'}", "--enable-logging=stderr", "--v=0",
         "--window-size=1280,900", *extra, url],
        capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    console = [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]
    return proc.stdout, console


def artifacts_dir(tmp_path: Path) -> Path:
    """Where screenshots are kept: ``$LOGSCAN_TEST_ARTIFACTS`` or the test's tmp dir."""
    root = os.environ.get("LOGSCAN_TEST_ARTIFACTS")
    out = Path(root) if root else tmp_path / "artifacts"
    out.mkdir(parents=True, exist_ok=True)
    return out
