"""``logscan scan``: the batch job."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from logscan.cli._accepted import AcceptedRuns
from logscan.cli._common import (
    console,
    err_console,
    fail,
    literal,
    note,
    one_line_errors,
    say,
    warn,
)

if TYPE_CHECKING:
    from rich.table import Table


class FailOn(str, Enum):
    """``--fail-on``: what, besides a usage error, makes ``logscan scan`` exit 1."""

    failed = "failed"
    skipped = "skipped"


def scan_command(
    path: Annotated[Path, typer.Argument(exists=True, help="Log directory (or one log) to scan.")],
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", exists=True, dir_okay=False, help="logscan.toml"),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Run directory (default reports/<dir name>).")
    ] = None,
    nominal: Annotated[
        Path | None,
        typer.Option(exists=True, file_okay=False, help="Nominal logs to fit the detectors on."),
    ] = None,
    models: Annotated[
        Path | None,
        typer.Option(exists=True, file_okay=False, help="Bundles written by `logscan fit`."),
    ] = None,
    detectors: Annotated[str | None, typer.Option(help="Comma-separated detector names.")] = None,
    llm: Annotated[
        str | None,
        typer.Option(
            help="LLM judge: none (default), local (embedded SmolLM2-135M), llamacpp, openai, "
            "or an OpenAI-compatible base URL."
        ),
    ] = None,
    llm_model: Annotated[
        str | None, typer.Option(help="Model name for the OpenAI-compatible backend.")
    ] = None,
    llm_budget: Annotated[
        str | None,
        typer.Option(
            "--llm-budget",
            help="What the LLM may spend: N requests (200) or a time (20m, 90s, 1h30m); "
            "the most uncertain frames are asked first, the rest keep no verdict.",
        ),
    ] = None,
    profile: Annotated[str | None, typer.Option(help="driving, manipulation or auto.")] = None,
    rate: Annotated[float | None, typer.Option(help="Sampling rate in Hz (default 2).")] = None,
    cascade: Annotated[
        bool | None,
        typer.Option(
            "--cascade/--no-cascade",
            help="Ask the LLM only where fast detectors say it is worth it.",
        ),
    ] = None,
    cache: Annotated[
        Path | None, typer.Option(help="Cache file (default .logscan-cache/cache.sqlite).")
    ] = None,
    executor: Annotated[
        str | None, typer.Option(help="Where to compute: local (default) or ray.")
    ] = None,
    address: Annotated[
        str | None,
        typer.Option(
            help="Ray cluster for --executor ray: auto or ray://host:10001 (default: start a local one)."
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Fail a log (exit code 1) when perception covers under 90 % of a camera's frames.",
        ),
    ] = False,
    labels: Annotated[
        Path | None,
        typer.Option(
            "--labels",
            exists=True,
            help="Label map for numeric class ids (one name per line, or 'id name' pairs).",
        ),
    ] = None,
    keep_going: Annotated[
        bool,
        typer.Option(
            "--keep-going",
            help="When the LLM endpoint fails for good, finish with the other detectors (exit 0).",
        ),
    ] = False,
    fail_on: Annotated[
        FailOn,
        typer.Option(
            "--fail-on",
            case_sensitive=False,
            help="What sets exit code 1: failed logs (default), or skipped ones too.",
        ),
    ] = FailOn.failed,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    accepted: AcceptedRuns = None,
    ignore_verdicts: Annotated[
        bool,
        typer.Option(
            "--ignore-verdicts",
            help="Do not fit on the intervals accepted in the run directory (by default "
            "its accepted verdicts are nominal data).",
        ),
    ] = False,
) -> None:
    """Scan a log directory: sample, describe, detect, fuse, and write results, recordings and a report.

    Each log ends scanned, skipped (no camera topic, an empty log, no selected camera:
    not a failure) or failed (unreadable, corrupt, an unsupported encoding); the report
    lists every log it did not scan, with the reason.

    Exit codes: 0 when every readable log was scanned or skipped for a stated reason;
    1 when a log failed (with --strict: also a camera under 90 % perception coverage;
    with --fail-on skipped: also a skipped log); 2 for a usage or configuration error.
    """
    from rich.table import Table

    from logscan.cli._progress import make_progress, rich_bars
    from logscan.config import llm_overrides, load_config
    from logscan.pipeline import default_out, scan

    overrides: dict[str, Any] = {
        "scan.nominal": str(nominal) if nominal else None,
        "scan.models": str(models) if models else None,
        "scan.detectors": [d.strip() for d in detectors.split(",") if d.strip()]
        if detectors
        else None,
        "scan.profile": profile,
        "scan.rate_hz": rate,
        "scan.cache": str(cache) if cache else None,
        "scan.executor": executor,
        "scan.ray_address": address,
        "llm.cascade": cascade,
        "scan.strict": True if strict else None,
        "describe.annotations.labels": str(labels) if labels else None,
        "llm.keep_going": True if keep_going else None,
        "llm.budget": llm_budget,
        **llm_overrides(llm, llm_model),
    }
    with one_line_errors():
        cfg = load_config(config, overrides)
        run_dir = out or default_out(path)
        if accepted:
            from logscan.cli._accepted import models_with_accepted

            overrides["scan.models"] = str(models_with_accepted(cfg, path, run_dir, accepted))
            overrides["scan.nominal"] = None  # fitted now: the scan loads the bundles
            cfg = load_config(config, overrides)
        with rich_bars(disable=as_json or not err_console.is_terminal) as bars:
            progress = make_progress(bars, quiet=as_json)
            try:
                # --accepted RUN names the runs to learn from; else the run's own verdicts
                teach = not ignore_verdicts and not accepted
                run = scan(path, cfg, out=run_dir, progress=progress, verdicts=teach)
            finally:
                progress.close()
    s = run.summary
    for w in s.get("warnings", []):
        warn(w)
    for n in s.get("notes", []):
        note(n)
    if run.meta.get("incremental", {}).get("outputs_kept") and not as_json:
        note(
            "no log, setting or verdict changed since this run's last scan: its tables and report are kept as they are"
        )
    if as_json:
        extra = {k: run.meta[k] for k in ("review_cost",) if k in run.meta}
        causes = (run.meta.get("causes") or {}).get("causes")
        if causes is not None:
            extra["causes"] = len(causes)
        typer.echo(json.dumps({"run": str(run.dir), **s, **extra}, indent=2))
    else:
        t = Table(title=f"logscan scan {path}", show_header=False)
        for key, value in s.items():  # every count of run.json's summary, in its order
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            t.add_row(key.replace("_", " "), str(value))
            if key == "logs_skipped":
                for reason, n in (s.get("logs_skipped_by_reason") or {}).items():
                    t.add_row(f"  {literal(reason)}", str(n))
        t.add_row("judged by", literal(", ".join(run.meta.get("models", []))) or "-")
        console.print(t)
        cov = coverage_table(run.meta.get("logs", {}))
        if isinstance(cov, str):
            say(cov)
        elif cov is not None:
            console.print(cov)
        if run.meta.get("llm_note"):
            console.print(run.meta["llm_note"], highlight=False)
        say(f"report: {run.dir / 'index.html'}")
    if s.get("llm_breaker") and not cfg.llm.keep_going:  # with --keep-going: a warning above
        raise fail(
            f"LLM endpoint failed, scan stopped: {s['llm_breaker']} "
            "(--keep-going finishes with the other detectors)"
        )
    if not s.get("logs"):  # never a silent success: nothing was scanned
        raise fail(s["errors"][-1] if s.get("errors") else f"{path}: no log found")
    if s.get("logs_failed"):
        raise typer.Exit(1)
    if fail_on is FailOn.skipped and s.get("logs_skipped"):
        raise fail(f"{s['logs_skipped']} log(s) skipped (--fail-on skipped)")


def coverage_table(logs: dict[str, Any]) -> Table | str | None:
    """Per log and camera: description states and coverage (fully covered cameras summed up;
    a line instead of an empty table when every camera is)."""
    from rich.table import Table

    t = Table(title="perception coverage (2 Hz frames)")
    for col in ("log", "camera", "perception", "described", "empty", "unmatched", "no source",
                "coverage", "lag"):  # fmt: skip
        t.add_column(col, justify="left" if col in ("log", "camera", "perception") else "right")
    full = 0
    for name, meta in logs.items():
        for cam, c in (meta.get("cameras") or {}).items():
            if c.get("coverage") == 1.0:
                full += 1
                continue
            cov = c.get("coverage")
            lag = c.get("lag_ms")
            t.add_row(
                literal(name),
                literal(cam),
                literal(c.get("perception_topic") or "-"),
                str(c.get("described", 0)),
                str(c.get("empty", 0)),
                str(c.get("unmatched", 0)),
                str(c.get("no_source", 0)),
                "-" if cov is None else f"{100 * cov:.0f} %",
                "-" if lag is None else f"{lag:.0f} ms",
            )
    if not t.row_count:
        return (
            f"perception coverage: every sampled frame of {full} camera(s) observed"
            if full
            else None
        )
    if full:
        t.caption = f"+ {full} camera(s) not listed: every sampled frame observed"
    return t


def register(app: typer.Typer) -> None:
    app.command("scan")(scan_command)
