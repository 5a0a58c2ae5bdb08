"""A find result as a folder a reviewer works in like a run: the same report, verdicts, clips.

``write_result`` writes ``results.parquet`` (the hits' frames, each the source run's row
with a ``similarity`` score), ``intervals.parquet`` (one interval per hit, numbered by
rank), ``run.json`` and ``find.json`` (the query and the runs searched), the keyframes'
thumbnails, the HTML report (:func:`logscan.outputs.html.write_report`: the scan's
review queue and log pages over the hits) and a rerun blueprint per hit that opens the
source recording paused on the hit (``blueprints/hit-N.rbl``). ``logscan review FIND
--confirm N`` records a verdict on hit N in ``FIND/reviews.json``; ``logscan export FIND
--clips`` cuts each hit's clip from its source log (:func:`export_clips`).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from logscan._io import atomic_write_text
from logscan.errors import LogscanError, OutputError
from logscan.records import Interval, Reason
from logscan.search.hits import SIMILARITY
from logscan.search.query import Query, RunIndex
from logscan.search.schema import FIND_FILE

BLUEPRINTS = "blueprints"


def is_result(path: Path | str) -> bool:
    return (Path(path) / FIND_FILE).is_file()


def hit_log(hit: Any, several: bool) -> str:
    """The log's name in the result: the run's own, prefixed with the run where several were searched."""
    return f"{hit['run']}/{hit['log']}" if several else str(hit["log"])


def _frames(hits: Any, held: Any, runs: Sequence[RunIndex], out: Path) -> Any:
    """The hits' frames as result rows: the source run's row, renamed, with its thumbnail copied."""
    import pandas as pd

    from logscan.outputs.thumbs import thumbnail_relpath

    several = len(runs) > 1
    names = {(str(h["run"]), str(h["log"])): hit_log(h, several) for h in hits.to_dict("records")}
    parts = []
    for run in runs:
        mine = held[held["run"] == run.name]
        if not len(mine):
            continue
        try:
            rows = pd.read_parquet(run.dir / "results.parquet")
        except Exception as err:  # pyarrow raises several types for a damaged file
            raise OutputError(f"{str(run.dir / 'results.parquet')!r}: cannot read: {err}") from err
        keys = mine[["log", "topic", "t_ns", "score", "rank"]]
        joined = rows.merge(keys, on=["log", "topic", "t_ns"], how="inner")
        # each log's first sampled frame too, so the pages' times count from the log's start
        # (as the hits' start_s and LOG@SECONDS do)
        logs = set(mine["log"])
        firsts = rows[rows["log"].isin(logs)].sort_values("t_ns").groupby("log", sort=False).head(1)
        firsts = firsts.merge(keys, on=["log", "topic", "t_ns"], how="left", indicator=True)
        firsts = firsts[firsts.pop("_merge") == "left_only"]
        joined = pd.concat([joined, firsts], ignore_index=True)
        joined["log"] = [names.get((run.name, str(x)), str(x)) for x in joined["log"]]
        thumbs = []
        for r in joined.itertuples(index=False):
            src = str(getattr(r, "thumb", "") or "")
            if not src or not (run.dir / src).is_file():
                thumbs.append("")
                continue
            rel = thumbnail_relpath(str(r.log), str(r.topic), int(r.t_ns))
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(run.dir / src, out / rel)
            thumbs.append(rel)
        joined["thumb"] = thumbs
        parts.append(joined)
    frames = (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["log", "topic", "t_ns"])
    )
    floor = float(hits["score"].min()) if len(hits) else 0.0
    if "score" not in frames.columns:
        frames["score"], frames["rank"] = float("nan"), pd.NA
    frames[f"score_{SIMILARITY}"] = frames.pop("score").astype("float64") if len(frames) else []
    frames[f"threshold_{SIMILARITY}"] = floor
    frames[f"flag_{SIMILARITY}"] = (frames[f"score_{SIMILARITY}"] >= floor).astype("boolean")
    frames.loc[frames[f"score_{SIMILARITY}"].isna(), f"flag_{SIMILARITY}"] = pd.NA
    frames["interval_id"] = frames.pop("rank").astype("Int64") if len(frames) else []
    return frames.sort_values(["log", "topic", "t_ns"]).reset_index(drop=True)


def _intervals(hits: Any, query: Query, several: bool) -> list[Interval]:
    out = []
    for h in hits.to_dict("records"):
        where = (
            f"interval {h['interval']} of {h['run']}" if int(h["interval"]) >= 0 else f"{h['run']}"
        )
        flagged = "flagged" if h["flagged"] else "not flagged by the scan"
        text = f"similarity {h['score']:.3f} to {query.label} · {where} · {flagged}"
        out.append(
            Interval(
                id=int(h["rank"]), log=hit_log(h, several), topic=str(h["topic"]),
                start_ns=int(h["start_ns"]), end_ns=int(h["end_ns"]), n_frames=int(h["n_frames"]),
                detectors=(SIMILARITY,), peak_t_ns=int(h["peak_t_ns"]), peak_score=float(h["score"]),
                reasons=(Reason(SIMILARITY, text, float(h["score"]), 0.0),),
            )
        )  # fmt: skip
    return out


def _blueprints(out: Path, hits: Any) -> dict[int, str]:
    """One blueprint per hit: the source recording's layout, paused and looping on the hit."""
    from logscan.outputs.blueprint import default_blueprint

    written = {}
    for h in hits.to_dict("records"):
        path = out / BLUEPRINTS / f"hit-{int(h['rank'])}.rbl"
        path.parent.mkdir(parents=True, exist_ok=True)
        bp = default_blueprint([str(h["topic"])], select=(int(h["start_ns"]), int(h["end_ns"])))
        bp.save("logscan", str(path))
        written[int(h["rank"])] = str(path)
    return written


def write_result(
    out: Path | str,
    hits: Any,
    held: Any,
    query: Query,
    runs: Sequence[RunIndex],
    *,
    page: bool = True,
) -> Path:
    """Write the find result folder ``out`` (see the module doc); return its ``index.html``
    (or ``find.json`` without ``page``)."""
    from logscan.outputs.html import write_report
    from logscan.outputs.sinks import write_run_json
    from logscan.outputs.tables import intervals_frame, write_parquet

    out = Path(out)
    if (out / "run.json").is_file() and not is_result(out):
        raise OutputError(f"{str(out)!r}: is a scan's run directory; give find another --out")
    out.mkdir(parents=True, exist_ok=True)
    several = len(runs) > 1
    frames = _frames(hits, held, runs, out)
    intervals = intervals_frame(_intervals(hits, query, several))
    blueprints = _blueprints(out, hits)
    hit_rows = []
    for h in hits.to_dict("records"):
        hit_rows.append(
            {
                **h,
                "result_log": hit_log(h, several),
                "blueprint": blueprints.get(int(h["rank"]), ""),
            }
        )
    doc = {"query": query.label, "source": query.source, "weight": query.weight,
           "runs": [str(r.dir) for r in runs], "hits": hit_rows}  # fmt: skip
    atomic_write_text(out / FIND_FILE, json.dumps(doc, indent=1, default=str))
    meta = {
        "title": f"logscan find · {query.label}",
        "root": str(out.resolve()),
        "out": str(out.resolve()),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "find": {"query": query.label, "runs": [str(r.dir) for r in runs], "hits": len(hit_rows)},
        "rrd": {r["result_log"]: r["rrd"] for r in hit_rows if r["rrd"]},
        "logs": {r["result_log"]: {"profile": r["profile"]} for r in hit_rows},
        "summary": {
            "logs": len({r["result_log"] for r in hit_rows}),
            "logs_scanned": len({r["result_log"] for r in hit_rows}),
        },
    }
    write_parquet(frames, out / "results.parquet")
    write_parquet(intervals, out / "intervals.parquet")
    write_run_json(out, meta)
    if not page:
        return out / FIND_FILE
    return write_report(out, frames, intervals, meta)


def load_hits(out: Path | str) -> list[dict[str, Any]]:
    """The hits a find result holds (``find.json``)."""
    path = Path(out) / FIND_FILE
    try:
        return list(json.loads(path.read_text(encoding="utf-8"))["hits"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise LogscanError(f"{str(path)!r}: not a find result: {err}") from err


def export_clips(out: Path | str, *, pad_ns: int, dest: Path | None = None) -> list[Path]:
    """An MCAP clip of every hit of a find result, cut from its source log."""
    from logscan.logs import write_clip
    from logscan.outputs._names import slug

    out = Path(out)
    target = dest or out / "clips"
    written = []
    for h in load_hits(out):
        src = Path(str(h["path"]))
        if not src.exists():
            raise LogscanError(f"{str(src)!r}: source log of hit {h['rank']} is gone")
        path = target / f"{slug(str(h['result_log']))}_hit{int(h['rank'])}.mcap"
        write_clip(src, path, max(0, int(h["start_ns"]) - pad_ns), int(h["end_ns"]) + pad_ns)
        written.append(path)
    return written


__all__ = ["BLUEPRINTS", "FIND_FILE", "export_clips", "is_result", "load_hits", "write_result"]
