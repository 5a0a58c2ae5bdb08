"""Scan progress when stderr is not a terminal: plain lines per log and stage, and a heartbeat."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from logscan.cli._progress import LineProgress, RichStageProgress, rich_bars, text_bar

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_text_bar_fills_in_proportion_and_caps_at_the_total() -> None:
    assert text_bar(0, 20, width=10) == "[----------] 0/20   0%"
    assert text_bar(6, 20, width=10) == "[###-------] 6/20  30%"
    assert text_bar(30, 20, width=10) == "[##########] 20/20 100%"
    assert text_bar(7, None) == "7"


def test_line_progress_prints_each_stage_and_throttles_within_one() -> None:
    out, clock = io.StringIO(), Clock()
    p = LineProgress(out, every_s=5.0, heartbeat=False, clock=clock)
    p.log_started("drive/a.mcap", 40)
    p.stage("detectors")
    clock.t += 30  # fitting takes a while: nothing advances...
    p.tick()  # ...so the heartbeat says it is still running
    p.stage("frames", 40)
    for _ in range(8):  # 8 batches of 4 frames, 1 s apart: at most one line per 5 s
        clock.t += 1
        p.frames_done(4)
    p.stage("llm", 3)
    clock.t += 2
    p.frames_done(3)
    p.log_finished("drive/a.mcap", None)
    p.log_started("drive/b.mcap", 10)
    p.log_finished("drive/b.mcap", "'b.mcap': not an MCAP file")
    lines = out.getvalue().splitlines()
    text = "\n".join(lines)
    assert all(re.match(r"\[\s*\d+s\] ", line) for line in lines)
    assert "log 1: drive/a.mcap: started, ~40 frames" in text
    assert "log 1: drive/a.mcap: detectors still running (30 s)" in text
    assert "log 1: drive/a.mcap: detectors running" in text
    assert "log 1: drive/a.mcap: detectors done (30 s)" in text
    frame_lines = [line for line in lines if ": frames [" in line]
    # the stage start, one throttled line mid-way, and the stage's end with its duration
    assert frame_lines[0].endswith("0/40   0% (0 s)")
    assert 1 <= len(frame_lines) - 2 <= 2
    assert frame_lines[-1].endswith("32/40  80% (8 s)")
    assert "log 1: drive/a.mcap: llm [####################] 3/3 100% (2 s)" in text
    assert re.search(r"log 1: drive/a\.mcap: done \(\d+ s\)", text)
    assert "log 2: drive/b.mcap: FAILED: 'b.mcap': not an MCAP file" in text


def test_line_progress_heartbeat_thread_prints_while_nothing_moves() -> None:
    out = io.StringIO()
    with LineProgress(out, every_s=0.2) as p:
        p.log_started("x.mcap", 5)
        p.stage("detectors")
        time.sleep(0.9)
    beats = [line for line in out.getvalue().splitlines() if "still running" in line]
    assert len(beats) >= 2
    n = len(out.getvalue())
    time.sleep(0.5)
    assert len(out.getvalue()) == n  # closed: the thread is gone


def test_line_progress_counts_frames_for_callers_without_stage_hooks() -> None:
    out, clock = io.StringIO(), Clock()
    p = LineProgress(out, every_s=0.0, heartbeat=False, clock=clock)
    p.log_started("ray: 3 logs", 3)
    p.frames_done(1)
    assert out.getvalue().splitlines()[-1].endswith("frames [#######-------------] 1/3  33% (0 s)")


def test_line_progress_survives_a_closed_stream() -> None:
    out = io.StringIO()
    p = LineProgress(out, heartbeat=False)
    out.close()
    p.log_started("x.mcap", 5)  # no exception: progress never fails a scan
    p.log_finished("x.mcap", None)


def test_rich_stage_progress_gives_each_stage_its_own_bar_length() -> None:
    with rich_bars(disable=True) as bars:
        p = RichStageProgress(bars)
        p.log_started("a.mcap", 40)
        p.stage("frames", 40)
        p.frames_done(40)
        p.stage("llm", 7)
        task = bars.tasks[0]
        assert (task.total, task.completed) == (7, 0) and task.description.endswith("llm")
        p.frames_done(7)
        p.log_finished("a.mcap", None)
        assert bars.tasks[0].completed == bars.tasks[0].total


@pytest.mark.slow
def test_scan_with_stderr_in_a_pipe_prints_progress_lines(tmp_path: Path) -> None:
    log = SAMPLES / "drive" / "anomalous_stop_sign_01.mcap"
    env = {**os.environ, "COLUMNS": "100"}
    env.pop("FORCE_COLOR", None)
    cmd = [sys.executable, "-m", "logscan.cli", "scan", str(log), "--out", str(tmp_path / "run"),
           "--cache", str(tmp_path / "c.sqlite"), "--llm", "none"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    err = done.stderr
    assert "1 log to scan" in err
    assert "log 1/1: anomalous_stop_sign_01.mcap: started" in err
    assert re.search(r"anomalous_stop_sign_01\.mcap: frames \[#+\] (\d+)/\1 100%", err)
    assert "anomalous_stop_sign_01.mcap: done" in err
    assert "\x1b[" not in err  # no terminal escapes in a log file
    assert "No LLM judged this scan" in done.stdout
