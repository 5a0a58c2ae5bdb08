"""``logscan find``: the moments of one or many runs like a text or like a moment already found."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from logscan.cli._common import console, fail, literal, one_line_errors, say


def default_out(label: str) -> Path:
    """``reports/find-<words>-<hash>``: one folder per query."""
    words = "-".join(re.findall(r"[a-z0-9]+", label.lower()))[:40].strip("-") or "query"
    return Path("reports") / f"find-{words}-{hashlib.sha256(label.encode()).hexdigest()[:6]}"


def hits_json(hits: Any) -> list[dict[str, Any]]:
    rows = hits.to_dict("records")
    return [{k: (v.item() if hasattr(v, "item") else v) for k, v in r.items()} for r in rows]


def hits_table(hits: Any, title: str) -> Table:
    table = Table(title=title, title_justify="left", pad_edge=False)
    for name, justify in (("#", "right"), ("score", "right"), ("run · log · camera", "left"),
                          ("time (s)", "right"), ("frames", "right"), ("flagged", "left"),
                          ("description at the best frame", "left"), ("keyframe", "left")):  # fmt: skip
        table.add_column(name, justify=justify, overflow="fold")  # type: ignore[arg-type]
    for h in hits.to_dict("records"):
        desc = str(h["description"]).splitlines()
        iv = f" (interval {h['interval']})" if int(h["interval"]) >= 0 else ""
        table.add_row(
            str(h["rank"]), f"{h['score']:.3f}", literal(f"{h['run']} · {h['log']} · {h['topic']}"),
            f"{h['start_s']:.1f}–{h['end_s']:.1f}", str(h["n_frames"]),
            ("yes" if h["flagged"] else "no") + iv,
            literal("; ".join(d.lstrip("- ") for d in desc[:3]) or "–"), literal(h["keyframe"] or "–"),
        )  # fmt: skip
    return table


def run_find(
    runs: list[Path],
    text: str | None,
    *,
    like: str | None,
    by: str | None,
    weight: float,
    where: list[str],
    top: int,
    include_self: bool,
    out: Path | None,
    page: bool,
    as_json: bool,
) -> None:
    """One find: search, write the result folder, print the hits."""
    from logscan.search import search, write_result

    hits, held, query, opened = search(
        runs, text, like=like, by=by, weight=weight, where=where, top=top,  # type: ignore[arg-type]
        include_self=include_self,
    )  # fmt: skip
    dest = out or default_out(query.label)
    written = write_result(dest, hits, held, query, opened, page=page)
    if as_json:
        doc = {"query": query.label, "runs": [str(r.dir) for r in opened], "out": str(dest),
               "page": str(written) if page else None, "hits": hits_json(hits)}  # fmt: skip
        typer.echo(json.dumps(doc, indent=2, ensure_ascii=False, default=str))
        return
    if len(hits):
        n = len(opened)
        console.print(
            hits_table(hits, f"{len(hits)} moments like {query.label}, in {n} run{'s' * (n != 1)}")
        )
    else:
        say(f"no frame like {query.label} under the filters given")
    say(f"{'page' if page else 'result'}: {written}")
    if len(hits):
        say(
            f"record a verdict: logscan review {dest} --confirm N | --accept N; clips: logscan export {dest} --clips"
        )


def find_command(
    args: Annotated[
        list[str],
        typer.Argument(
            metavar="RUN... [TEXT]", help="Runs (or folders of runs), then the text to find."
        ),
    ],
    like: Annotated[
        str | None,
        typer.Option(
            "--like",
            metavar="RUN:N|LOG@T",
            help="More like interval N of RUN, or like LOG at T seconds.",
        ),
    ] = None,
    by: Annotated[
        str | None,
        typer.Option(
            "--by", help="image, text or both (default: text for a text, both for --like)."
        ),
    ] = None,
    weight: Annotated[
        float, typer.Option("--weight", help="The image share of --by both (0..1).")
    ] = 0.5,
    where: Annotated[
        list[str] | None,
        typer.Option(
            "--where", help="profile=P, camera=TOPIC, log=NAME, time=A..B (s), flagged, unreviewed."
        ),
    ] = None,
    top: Annotated[int, typer.Option("--top", "-k", help="How many moments (intervals).")] = 10,
    include_self: Annotated[
        bool,
        typer.Option("--include-self", help="Keep the --like moment's own frames among the hits."),
    ] = False,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Result folder (default reports/find-…).")
    ] = None,
    page: Annotated[
        bool, typer.Option("--page/--no-page", help="Write the HTML review page.")
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the hits as JSON.")] = False,
) -> None:
    """Find the moments of RUN... like a text, or like an interval or moment (--like).

    Each run's frame index (RUN/index/, written by the scan) is searched; the hits are
    ranked, merged into intervals and written as a review page with verdicts and clips.
    """
    if by is not None and by not in ("image", "text", "both"):
        raise fail(f"--by must be image, text or both, not {by!r}", code=2)
    items = list(args)
    text = None
    if like is None:
        if len(items) < 2:
            raise fail("give RUN... and then the text to find (or --like RUN:N)", code=2)
        text = items.pop()
    with one_line_errors():
        run_find(
            [Path(a) for a in items], text, like=like, by=by, weight=weight, where=where or [],
            top=top, include_self=include_self, out=out, page=page, as_json=as_json,
        )  # fmt: skip


def register(app: typer.Typer) -> None:
    app.command("find")(find_command)
