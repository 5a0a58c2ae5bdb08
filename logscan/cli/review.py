"""``logscan review``: list a run's open intervals; accept, confirm or reopen one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from logscan.cli._common import console, fail, literal, one_line_errors, say, warn


def _row_json(r: dict[str, Any]) -> dict[str, Any]:
    rev = r["review"]
    return {
        "id": r["id"], "key": r["key"], "state": r["state"], "log": r["log"], "topic": r["topic"],
        "start_ns": r["start_ns"], "end_ns": r["end_ns"], "start_s": r["start_s"],
        "duration_s": r["duration_s"], "n_frames": r["n_frames"], "detectors": r["detectors"],
        "peak": None if r["peak"] is None or r["peak"] != r["peak"] else float(r["peak"]),
        "reasons": r["reasons"],
        "review": None if rev is None else {"verdict": rev.verdict, "by": rev.by, "at": rev.at, "note": rev.note},
    }  # fmt: skip


def _table(rows: list[dict[str, Any]], title: str) -> Table:
    table = Table(title=title, title_justify="left", pad_edge=False)
    for name, justify in (("#", "right"), ("id", "left"), ("state", "left"), ("log · camera", "left"),
                          ("time (s)", "right"), ("peak", "right"), ("why", "left")):  # fmt: skip
        table.add_column(name, justify=justify, overflow="fold")  # type: ignore[arg-type]
    for r in rows:
        time = f"{r['start_s']:.1f}–{r['end_s']:.1f}" if r["start_s"] == r["start_s"] else "–"
        peak = "–" if r["peak"] is None or r["peak"] != r["peak"] else f"{float(r['peak']):.2f}"
        state = r["state"] + (f" ({r['review'].note})" if r["review"] and r["review"].note else "")
        table.add_row(
            str(r["id"]), r["key"], literal(state), literal(f"{r['log']} · {r['topic']}"), time, peak,
            literal(r["reasons"][0] if r["reasons"] else "–"),
        )  # fmt: skip
    return table


def _rerender(run: Path) -> None:
    """Re-render the report pages, when the run has them, so they show the new state."""
    if not (run / "index.html").is_file():
        return
    from logscan.errors import LogscanError
    from logscan.reporting import rebuild_report

    try:
        say(f"report: {rebuild_report(run)}")
    except LogscanError as err:
        warn(
            f"the verdict is stored, but the report was not re-rendered ({err}); run: logscan report {run}"
        )


def _record(run: Path, log: str) -> None:
    """Rewrite the log's review sidecar recording, when the run has a recording of it."""
    from logscan.errors import LogscanError
    from logscan.outputs.rerun_review import write_review_recording
    from logscan.pipeline.run import Run
    from logscan.review import load_intervals, load_reviews
    from logscan.search.result import is_result

    if is_result(run):  # a find result's recordings are its source runs': not rewritten here
        return
    try:
        rel = Run.load(run).meta.get("rrd", {}).get(log)
        if not rel:
            return
        ivs = load_intervals(run).to_dict("records")
        path = write_review_recording(run / rel, log, ivs, load_reviews(run))
        say(f"recording: {path}")
    except LogscanError as err:
        warn(f"the verdict is stored, but the recording's review state was not updated ({err})")


def review_command(
    run: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="A run directory.")],
    accept: Annotated[
        str | None,
        typer.Option(
            "--accept", metavar="N", help="Interval N (or its iv-… id) is benign after all."
        ),
    ] = None,
    confirm: Annotated[
        str | None,
        typer.Option(
            "--confirm", metavar="N", help="Interval N (or its iv-… id) is a real anomaly."
        ),
    ] = None,
    reopen: Annotated[
        str | None, typer.Option("--reopen", metavar="N", help="Drop the verdict on interval N.")
    ] = None,
    note: Annotated[
        str | None, typer.Option("--note", help="Why (stored with the verdict).")
    ] = None,
    accept_cause: Annotated[
        str | None,
        typer.Option(
            "--accept-cause",
            metavar="C",
            help="Every interval of cause C (its number or c-… id) is benign after all.",
        ),
    ] = None,
    confirm_cause: Annotated[
        str | None,
        typer.Option(
            "--confirm-cause", metavar="C", help="Every interval of cause C is a real anomaly."
        ),
    ] = None,
    causes: Annotated[
        bool,
        typer.Option(
            "--causes", help="List the run's causes (intervals grouped by what flagged them)."
        ),
    ] = False,
    all_: Annotated[
        bool, typer.Option("--all", help="List every interval with its state, not only open ones.")
    ] = False,
    find_similar: Annotated[
        bool,
        typer.Option(
            "--find-similar",
            help="With --confirm: list every moment like the confirmed interval (logscan find).",
        ),
    ] = False,
    find_in: Annotated[
        list[Path] | None,
        typer.Option(
            "--find-in",
            metavar="RUNS",
            help="With --find-similar: search these runs (or folders of runs) too.",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the list as JSON.")] = False,
) -> None:
    """List the open intervals of RUN, or record a verdict on one (stored in RUN/reviews.json).

    Verdicts are who ($USER) and when (UTC); they stay with the interval across
    a rescan that finds it unchanged. The report pages are re-rendered.
    """
    from logscan.reporting import review_queue
    from logscan.review import load_intervals, load_reviews, set_verdict, stale

    actions = [(v, ref) for v, ref in (("accepted", accept), ("confirmed", confirm), ("open", reopen)) if ref is not None]  # fmt: skip
    on_cause = [(v, ref) for v, ref in (("accepted", accept_cause), ("confirmed", confirm_cause)) if ref is not None]  # fmt: skip
    if len(actions) + len(on_cause) > 1:
        raise fail("give one of --accept, --confirm, --reopen, --accept-cause, --confirm-cause")
    if find_similar and (not actions or actions[0][0] != "confirmed"):
        raise fail("--find-similar goes with --confirm N")
    if note is not None and not on_cause and (not actions or actions[0][0] == "open"):
        raise fail("--note goes with --accept or --confirm (or --accept-cause, --confirm-cause)")
    with one_line_errors():
        if on_cause:
            _cause_verdict(run, *on_cause[0], note or "", as_json)
            return
        if causes:
            _list_causes(run, as_json)
            return
        if actions:
            verdict, ref = actions[0]
            iv, review = set_verdict(
                run,
                ref,
                None if verdict == "open" else verdict,  # type: ignore[arg-type]
                note=note or "",
            )
            where = f"interval {iv['id']} ({iv['key']}, {iv['log']} {iv['topic']})"
            if review is None:
                console.print(literal(f"{where}: open"), highlight=False, soft_wrap=True)
            else:
                text = f"{where}: {review.verdict} by {review.by} at {review.at}"
                console.print(
                    literal(text + (f": {review.note}" if review.note else "")),
                    highlight=False,
                    soft_wrap=True,
                )
            _rerender(run)
            _record(run, str(iv["log"]))
            if find_similar:
                _find_similar(run, int(iv["id"]), find_in or [], as_json)
            return
        rows = review_queue(run, include_all=all_)
        old = stale(load_intervals(run), load_reviews(run))
    if as_json:
        typer.echo(json.dumps([_row_json(r) for r in rows], indent=2, ensure_ascii=False))
        return
    what = "intervals" if all_ else "open intervals"
    if rows:
        console.print(_table(rows, f"{len(rows)} {what}, most anomalous first"))
        console.print(
            f"record a verdict: logscan review {run} --accept N | --confirm N [--note TEXT]",
            highlight=False,
        )
    else:
        say(f"no {what} in {run}")
    if old:
        warn(
            f"{len(old)} verdict(s) in {run / 'reviews.json'} name intervals this run no longer has"
        )


def _find_similar(run: Path, interval: int, more: list[Path], as_json: bool) -> None:
    """The moments like a confirmed interval, in its run and ``more`` (``logscan find --like``)."""
    from logscan.cli.find import run_find

    run_find([run, *more], None, like=f"{run}:{interval}", by=None, weight=0.5, where=[], top=10,
             include_self=False, out=None, page=True, as_json=as_json)  # fmt: skip


def _cause_verdict(run: Path, verdict: str, ref: str, note: str, as_json: bool) -> None:
    from logscan.causes import set_cause_verdict

    cause, reviews = set_cause_verdict(run, ref, verdict, note=note)  # type: ignore[arg-type]
    if as_json:
        typer.echo(json.dumps({"cause": cause.as_json(), "verdict": verdict, "intervals": list(cause.intervals)}, indent=2, ensure_ascii=False))  # fmt: skip
    else:
        what = f"“{cause.phrase}”" if cause.phrase else f"{cause.detector} (images)"
        by = next((r for r in reviews if r is not None), None)
        who = f" by {by.by} at {by.at}" if by is not None else ""
        say(f"cause {cause.number} ({cause.id}, {what}): {verdict} on {cause.size} interval(s) in {len(cause.logs)} log(s){who}")  # fmt: skip
    _rerender(run)
    for log in cause.logs:
        _record(run, log)


def _list_causes(run: Path, as_json: bool) -> None:
    from logscan.causes import load_causes
    from logscan.pipeline.run import Run
    from logscan.review import load_reviews

    causes = load_causes(Run.load(run).meta)
    reviews = load_reviews(run)
    rows = []
    for c in causes:
        states = [reviews[k].verdict if k in reviews else "open" for k in c.intervals]
        rows.append({**c.as_json(), "states": {s: states.count(s) for s in ("open", "accepted", "confirmed")}})  # fmt: skip
    if as_json:
        typer.echo(json.dumps(rows, indent=2, ensure_ascii=False))
        return
    if not rows:
        say(f"no causes in {run} (no flagged interval, or a run scanned before causes: rescan)")
        return
    table = Table(
        title=f"{len(rows)} causes, most intervals first", title_justify="left", pad_edge=False
    )
    for name in (
        "C",
        "id",
        "intervals",
        "logs",
        "open",
        "detector",
        "flagged phrase",
        "nearest nominal",
    ):
        table.add_column(name, overflow="fold")
    for r in rows:
        table.add_row(
            str(r["number"]), r["id"], str(len(r["intervals"])), str(len(r["logs"])),
            str(r["states"]["open"]), literal(r["detector"]), literal(r["phrase"] or "(images)"),
            literal(r["nearest"] or "–"),
        )  # fmt: skip
    console.print(table)
    say(
        f"one verdict for a cause: logscan review {run} --accept-cause C | --confirm-cause C [--note TEXT]"
    )


def register(app: typer.Typer) -> None:
    app.command("review")(review_command)
