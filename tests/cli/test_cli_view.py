"""``logscan view``: the native viewer, a one-line error without a display, and ``--web``
(rerun's web viewer served over HTTP on loopback), fetched for real."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from typer.testing import CliRunner

from logscan.cli import app


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import rerun as rr

    path = tmp_path_factory.mktemp("view") / "log.rrd"
    rec = rr.RecordingStream("logscan-view-test")
    rec.save(str(path))
    rec.log("events", rr.TextLog("flagged: elephant on the road"))
    rec.flush()
    rec.disconnect()
    assert path.stat().st_size > 0
    return path


def test_web_dry_run_serves_on_loopback_ports(rrd: Path) -> None:
    out = CliRunner().invoke(
        app, ["view", str(rrd), "--web", "--web-port", "9391", "--grpc-port", "9877", "--dry-run"]
    )
    assert out.exit_code == 0, out.output
    cmd = out.stdout.split()
    assert cmd[1:8] == [
        "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", "9391", "--port", "9877"
    ]  # fmt: skip
    assert cmd[-1] == str(rrd)


def test_without_a_display_view_says_so_in_one_line(
    rrd: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = CliRunner().invoke(app, ["view", str(rrd)])
    assert out.exit_code == 1
    lines = out.output.strip().splitlines()
    assert len(lines) == 1, out.output
    assert "no display" in lines[0] and "logscan view --web" in lines[0]


def test_web_serves_the_viewer_page_and_the_recording(rrd: Path) -> None:
    web, grpc = _free_port(), _free_port()
    args = ["view", str(rrd), "--web", "--web-port", str(web), "--grpc-port", str(grpc)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "logscan.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")},
    )
    try:
        page = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                page = httpx.get(f"http://127.0.0.1:{web}/", timeout=2)
                break
            except httpx.TransportError:
                time.sleep(0.3)
        assert page is not None, f"nothing served (exit {proc.poll()})"
        assert page.status_code == 200 and "Rerun" in page.text
        wasm = httpx.get(f"http://127.0.0.1:{web}/re_viewer_bg.wasm", timeout=10)
        assert wasm.status_code == 200 and len(wasm.content) > 1_000_000
        with socket.create_connection(("127.0.0.1", grpc), timeout=5):
            pass  # the recording's gRPC server listens where the page is told to look
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
    said = [line for line in err.splitlines() if line.startswith("logscan view: serving")]
    assert len(said) == 1, err
    assert f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in said[0]
