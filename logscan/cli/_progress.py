"""Scan progress for the terminal (rich bars) and for logs, CI and ``nohup`` (plain lines).

The pipeline reports per log: ``log_started`` (frames expected), ``stage(name,
total)`` when it moves on (``detectors``: load or fit the detector bundle;
``frames``: sample, describe, detect; ``llm``: judge; ``outputs``: tables,
recording, report), ``frames_done(n)`` within the stage, ``log_finished``.

:class:`LineProgress` writes one plain line with a text bar whenever a stage
starts or ends and at most every ``every_s`` seconds in between, plus a
heartbeat line while nothing advances (fitting detectors or loading a model can
take a minute), so a user reading a CI log or ``nohup.out`` sees the scan move.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Any

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from logscan.cli._common import err_console, literal, printable
from logscan.pipeline.run import Progress as PipelineProgress

_BAR = 20


def text_bar(done: int, total: int | None, width: int = _BAR) -> str:
    """``[#####---------------]  5/20  25%`` (no bar when the total is unknown)."""
    if not total:
        return f"{done}"
    done = min(done, total)
    filled = round(width * done / total)
    return f"[{'#' * filled}{'-' * (width - filled)}] {done}/{total} {100 * done // total:3d}%"


class LineProgress(PipelineProgress):
    """Progress as plain lines (stderr is not a terminal)."""

    def __init__(
        self,
        stream: IO[str] | None = None,
        *,
        every_s: float = 5.0,
        heartbeat: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = float(every_s)
        self.clock = clock
        self.t0 = clock()
        self._lock = threading.RLock()
        self._log: str | None = None
        #: Each log's number in this scan (``log 37/454``), given when it is first reported.
        self._numbers: dict[str, int] = {}
        self._logs_total: int | None = None
        self._stage = ""
        self._done = 0
        self._total: int | None = None
        self._stage_t0 = self.t0
        self._log_t0 = self.t0
        self._expected = 0
        self._last_line = self.t0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if heartbeat:
            self._thread = threading.Thread(target=self._beat, name="logscan-progress", daemon=True)
            self._thread.start()

    # -- the pipeline's hooks -------------------------------------------------------------
    def logs_planned(self, total: int, reused: int) -> None:
        with self._lock:
            self._logs_total = int(total)
            kept = f", {reused} unchanged since the last scan (kept)" if reused else ""
            self._line(f"{total} log{'s' if total != 1 else ''} to scan{kept}")

    def log_started(self, name: str, frames_expected: int) -> None:
        with self._lock:
            self._log = name
            self._number(name)
            self._log_t0 = self.clock()
            self._expected = int(frames_expected)
            self._set_stage("reading", None)  # the log's perception/task topics
            self._line(
                f"{self._label(name)}: started, ~{frames_expected} frames at the sampling rate"
            )

    def stage(self, name: str, total: int | None = None) -> None:
        with self._lock:
            self._close_stage()
            self._set_stage(name, total)
            self._line(self._status())

    def frames_done(self, n: int) -> None:
        with self._lock:
            if self._stage == "reading":  # a caller without stage hooks: count against the total
                self._set_stage("frames", self._expected)
            self._done += int(n)
            if self._total is not None and self._done >= self._total:
                return  # the stage's end is printed when the next stage (or the log) starts
            if self.clock() - self._last_line >= self.every_s:
                self._line(self._status())

    def log_finished(self, name: str, error: str | None) -> None:
        with self._lock:
            self._close_stage()
            started = self._log == name
            took = self.clock() - self._log_t0 if started else 0.0
            verdict = f"FAILED: {error}" if error else "done"
            self._line(f"{self._label(name)}: {verdict} ({took:.0f} s)")
            self._log, self._stage, self._total, self._done = None, "", None, 0

    def log_skipped(self, name: str, reason: str) -> None:
        with self._lock:
            self._close_stage()
            self._line(f"{self._label(name)}: skipped: {reason}")
            self._log, self._stage, self._total, self._done = None, "", None, 0

    def _number(self, name: str) -> int:
        if name not in self._numbers:
            self._numbers[name] = len(self._numbers) + 1
        return self._numbers[name]

    def _label(self, name: str) -> str:
        """``log 37/454: <name>`` (every log counts: scanned, skipped and failed alike)."""
        total = f"/{self._logs_total}" if self._logs_total is not None else ""
        return f"log {self._number(name)}{total}: {name}"

    # -- lines ------------------------------------------------------------------------------
    def tick(self) -> None:
        """Print a heartbeat line if nothing was printed for ``every_s`` seconds."""
        with self._lock:
            if self.clock() - self._last_line >= self.every_s:
                self._line(self._status(still=True))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.every_s)):
            self.tick()

    def _set_stage(self, name: str, total: int | None) -> None:
        now = self.clock()
        self._stage, self._total, self._done, self._stage_t0 = name, total, 0, now

    def _close_stage(self) -> None:
        if not self._stage or self._stage == "reading":
            return
        took = self.clock() - self._stage_t0
        if self._done or self._total:
            bar = text_bar(self._done, self._total)
            self._line(f"{self._where()}{self._stage} {bar} ({took:.0f} s)")
        elif took >= 1.0:
            self._line(f"{self._where()}{self._stage} done ({took:.0f} s)")

    def _where(self) -> str:
        return f"{self._label(self._log)}: " if self._log else ""

    def _status(self, still: bool = False) -> str:
        if not self._stage:
            return "working"
        head = f"{self._where()}{self._stage}"
        took = self.clock() - self._stage_t0
        if self._total is None and not self._done:
            return f"{head} {'still running' if still else 'running'} ({took:.0f} s)"
        return f"{head} {text_bar(self._done, self._total)} ({took:.0f} s)"

    def _line(self, text: str) -> None:
        now = self.clock()
        self._last_line = now
        try:
            self.stream.write(f"[{now - self.t0:5.0f}s] {printable(text)}\n")
            self.stream.flush()
        except (OSError, ValueError):  # a closed pipe must not fail the scan
            pass


class RichStageProgress(PipelineProgress):
    """Rich bars per log on a terminal; the bar's label names the current stage."""

    def __init__(self, progress: Progress) -> None:
        self.p = progress
        self.task: Any = None
        self.name = ""
        self.failed_line: Callable[[str, str], None] = _print_error

    def log_started(self, name: str, frames_expected: int) -> None:
        self.name = name
        self.task = self.p.add_task(literal(name), total=frames_expected)

    def stage(self, name: str, total: int | None = None) -> None:
        if self.task is None:
            return
        # a new bar length per stage (None: indeterminate, e.g. fitting the detectors)
        self.p.update(
            self.task, description=literal(f"{self.name} · {name}"), total=total, completed=0
        )

    def frames_done(self, n: int) -> None:
        if self.task is not None:
            self.p.advance(self.task, n)

    def log_finished(self, name: str, error: str | None) -> None:
        if self.task is not None:
            task = self.p.tasks[self.task]
            self.p.update(
                self.task,
                total=task.completed or 1,
                completed=task.completed or 1,
                description=literal(name) + (" [red]failed" if error else ""),
            )
        if error:
            self.failed_line(name, error)
        self.task = None

    def log_skipped(self, name: str, reason: str) -> None:
        if self.p.disable:  # --json: lines only for errors; the summary counts the skips
            self.task = None
            return
        self.p.console.print(
            f"[dim]skipped:[/dim] {literal(name)}: {literal(reason)}",
            highlight=False,
            soft_wrap=True,
        )
        self.task = None

    def close(self) -> None:
        """Nothing to stop (rich's own context manager ends the live display)."""


def _print_error(name: str, error: str) -> None:
    err_console.print(
        f"[red]error:[/red] {literal(name)}: {literal(error)}", highlight=False, soft_wrap=True
    )


def rich_bars(disable: bool) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
        disable=disable,
    )


def make_progress(bars: Progress, *, quiet: bool = False) -> RichStageProgress | LineProgress:
    """Rich bars on a terminal, plain lines otherwise (``quiet``: lines only for errors)."""
    if err_console.is_terminal or quiet:
        return RichStageProgress(bars)
    return LineProgress(err_console.file)


__all__ = ["LineProgress", "RichStageProgress", "make_progress", "rich_bars", "text_bar"]
