"""``logscan llm check [URL] [--model M]``: can this endpoint serve the monitor, and how?"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from logscan.cli._common import console, fail, literal, one_line_errors, say, warn
from logscan.config import load_config

llm_app = typer.Typer(
    help="Check an OpenAI-compatible LLM endpoint.", no_args_is_help=True, add_completion=False
)


@llm_app.command("check")
def check_command(
    url: Annotated[
        str | None,
        typer.Argument(help="Base URL (ends in /v1); default: llm.base_url of --config."),
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", "-m", help="Model name (default: the only one served).")
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", exists=True, dir_okay=False, help="logscan.toml"),
    ] = None,
    api_key_env: Annotated[
        str | None,
        typer.Option(help="Environment variable holding the API key (default OPENAI_API_KEY)."),
    ] = None,
    timeout: Annotated[float, typer.Option(help="Seconds per request.")] = 60.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the findings as JSON.")] = False,
) -> None:
    """List the server's models, ask one chat request per response format, report what works."""
    from logscan.llm.doctor import check_endpoint

    with one_line_errors():
        cfg = load_config(config) if config else None
        base = url or (cfg.llm.base_url if cfg else "")
        if not base:
            raise fail("give the endpoint URL (e.g. http://127.0.0.1:8000/v1) or --config")
        name = model or (cfg.llm.model if cfg else "")
        key_env = api_key_env or (cfg.llm.api_key_env if cfg else "OPENAI_API_KEY")
        report = asyncio.run(
            check_endpoint(base, name, api_key_env=key_env or None, timeout_s=timeout)
        )
    if as_json:
        typer.echo(json.dumps(report.as_dict(), indent=2))
    else:
        say(f"endpoint  {report.base_url}")
        say(f"models    {', '.join(report.models) or '(none listed)'}")  # the server's names
        if report.model:
            say(f"model     {report.model}")
        console.print(f"api key   {'sent' if report.key_sent else 'none sent'}", highlight=False)
        if report.modes:
            t = Table(show_edge=False, box=None)
            for col in (
                "response_format",
                "accepted",
                "readable",
                "label",
                "logprobs",
                "latency s",
                "error",
            ):
                t.add_column(col)
            for m in report.modes:
                t.add_row(  # the label and the error are the server's words
                    m.mode,
                    "yes" if m.accepted else "no",
                    "yes" if m.readable else "no",
                    literal(m.label or "-"),
                    "-" if m.logprobs is None else ("yes" if m.logprobs else "no"),
                    "-" if m.latency_s is None else f"{m.latency_s:.2f}",
                    literal(m.error[:160] or "-"),
                )
            console.print(t)
            console.print(
                f"n > 1     {'-' if report.n is None else ('yes' if report.n else 'no')}",
                highlight=False,
            )
        if report.slots is not None or report.capacity is not None:
            cap = (
                f"{report.slots} slot(s)"
                if report.slots is not None
                else f"measured {report.capacity} at once"
            )
            console.print(f"capacity  {cap}", highlight=False)
            ttft = "-" if report.ttft_s is None else f"{report.ttft_s:.2f} s"
            tps = "-" if report.tokens_per_s is None else f"{report.tokens_per_s:.1f}"
            console.print(
                f"first token {ttft}, {tps} tokens/s (one streamed answer)", highlight=False
            )
            console.print(f"concurrency {report.concurrency}", highlight=False)
        if report.scoring is not None:
            p = "" if report.scoring_p is None else f", P(anomaly) = {report.scoring_p:.3f}"
            console.print(f"label     scored from logprobs: {report.scoring}{p}", highlight=False)
            for note in report.scoring_notes:
                say(f"          {note}")
        for note in report.notes:
            warn(note)
        if report.ok:
            console.print("\nuse:\n" + report.config_toml(), highlight=False, markup=False)
    if not report.ok:
        raise fail(f"{report.base_url}: cannot serve the monitor: {report.reason}")


def register(app: typer.Typer) -> None:
    app.add_typer(llm_app, name="llm")
