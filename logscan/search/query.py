"""``find``: the frames of one or many runs nearest a query, merged into ranked intervals.

A query is a text (embedded by the same MiniLM as the index's descriptions) or "more like
this": a run's interval (``RUN:N``, its frames' mean vectors) or a log's moment
(``LOG@SECONDS``, the nearest sampled frame), by image features, text, or both with a
weight (``score = weight * image similarity + (1 - weight) * text similarity``, inner
products of unit vectors). Each run's index returns its nearest candidates under the
``--where`` filters; their score is computed exactly from both stored vectors; hits of
one camera of one log no further apart than ``gap_s`` are one interval
(:func:`logscan.intervals.build_intervals` picks its peak), and the intervals are ranked
by their best frame.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from logscan.errors import ConfigError
from logscan.search.schema import COLUMNS, FIND_FILE, IMAGE_COLUMN, TEXT_COLUMN, SearchError
from logscan.search.store import FrameIndex, quote

By = Literal["image", "text", "both"]
#: Frames asked of each run per interval wanted (an interval holds a few to tens of frames).
FRAMES_PER_HIT = 20
MIN_CANDIDATES = 200
#: Hits of one camera no further apart than this are one interval.
GAP_S = 1.5
#: The query's own span is left out of its hits, widened by this much (``LOG@T``: the moment).
SELF_MARGIN_S = 2.0
_SCALARS = [name for name, _ in COLUMNS]


@dataclass(frozen=True)
class RunIndex:
    """One searched run: its folder, the name its hits carry, its index and ``run.json``."""

    dir: Path
    name: str
    index: FrameIndex
    meta: dict[str, Any]

    def log_path(self, log: str) -> str:
        root = Path(str(self.meta.get("root", "")))
        return str(root if root.is_file() or root.name == log else root / log)

    def rrd(self, log: str) -> str:
        rel = (self.meta.get("rrd") or {}).get(log)
        return str((self.dir / rel).resolve()) if rel else ""


@dataclass(frozen=True)
class Where:
    """The ``--where`` filters: a SQL condition on the index, and whether to drop reviewed hits."""

    sql: str = ""
    unreviewed: bool = False
    camera: str | None = None

    def for_run(self, run: RunIndex) -> str:
        parts = [self.sql] if self.sql else []
        if self.unreviewed:
            from logscan.review import load_reviews

            keys = sorted(load_reviews(run.dir))
            if keys:
                parts.append("interval_key NOT IN (" + ", ".join(quote(k) for k in keys) + ")")
        return " AND ".join(f"({p})" for p in parts)


@dataclass(frozen=True)
class Query:
    """Unit query vectors (either may be absent), the image weight, and the span to leave out."""

    label: str
    text: np.ndarray | None = None
    image: np.ndarray | None = None
    weight: float = 0.0
    exclude: tuple[str, str, str, int, int] | None = None  # run, log, topic, start, end
    source: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------- runs
def _is_run(p: Path) -> bool:
    return (p / "run.json").is_file()


def resolve_runs(paths: Sequence[Path | str]) -> list[Path]:
    """Run directories: each path that is one, the runs a find result searched, and the
    runs inside each other folder (down to three levels), in order, each once."""
    out: dict[Path, None] = {}
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise ConfigError(f"{str(p)!r}: no such file or directory")
        if (p / FIND_FILE).is_file():  # a find result: the runs it searched
            try:
                searched = json.loads((p / FIND_FILE).read_text(encoding="utf-8"))["runs"]
            except (OSError, ValueError, KeyError, TypeError) as err:
                raise SearchError(f"{str(p / FIND_FILE)!r}: not a find result: {err}") from err
            for r in resolve_runs([Path(x) for x in searched]):
                out.setdefault(r, None)
            continue
        if _is_run(p):
            out.setdefault(p.resolve(), None)
            continue
        found = sorted(
            {
                m.parent
                for pat in ("*/run.json", "*/*/run.json", "*/*/*/run.json")
                for m in p.glob(pat)
            }
        )
        found = [f for f in found if not (f / FIND_FILE).is_file()]  # a find result is no run
        if not found:
            raise SearchError(f"{str(p)!r}: not a logscan run directory, and no run inside it")
        for f in found:
            out.setdefault(f.resolve(), None)
    return list(out)


def _names(dirs: Sequence[Path]) -> list[str]:
    """Short unique names: the folder's name, with parents added where two runs share one."""
    depth = 1
    while True:
        names = ["/".join(d.parts[-depth:]) for d in dirs]
        if len(set(names)) == len(names) or depth > 8:
            return names
        depth += 1


def open_runs(paths: Sequence[Path | str]) -> list[RunIndex]:
    dirs = resolve_runs(paths)
    out = []
    for d, name in zip(dirs, _names(dirs), strict=True):
        index = FrameIndex.open(d)
        try:
            meta = json.loads((d / "run.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise SearchError(f"{str(d / 'run.json')!r}: cannot read the run: {err}") from err
        out.append(RunIndex(d, name, index, meta))
    return out


# ------------------------------------------------------------------------------- filters
_TIME = "time"


def _like(value: str) -> str:
    return value.replace("*", "%").replace("?", "_")


def parse_where(clauses: Sequence[str] | str) -> Where:
    """``profile=driving``, ``camera=/camera/front/*``, ``log=drive/*``, ``time=10..30`` (s from
    the log's start), ``flagged``, ``unreviewed``; several clauses (or comma-separated) all hold."""
    items = [clauses] if isinstance(clauses, str) else list(clauses)
    terms = [t.strip() for c in items for t in c.split(",") if t.strip()]
    sql: list[str] = []
    unreviewed = False
    camera = None
    for term in terms:
        key, eq, value = term.partition("=")
        key, value = key.strip().lower(), value.strip()
        if key in ("flagged", "unreviewed") and not eq:
            if key == "flagged":
                sql.append("flagged = true")
            else:
                unreviewed = True
        elif key in ("profile", "camera", "topic", "log") and value:
            col = {"camera": "topic"}.get(key, key)
            if any(ch in value for ch in "*?"):
                sql.append(f"{col} LIKE {quote(_like(value))}")
            else:
                sql.append(f"{col} = {quote(value)}")
            camera = value if col == "topic" else camera
        elif key == _TIME and ".." in value:
            lo, _, hi = value.partition("..")
            try:
                if lo.strip():
                    sql.append(f"t_s >= {float(lo.rstrip('s'))!r}")
                if hi.strip():
                    sql.append(f"t_s <= {float(hi.rstrip('s'))!r}")
            except ValueError:
                raise ConfigError(f"--where {term!r}: time takes START..END in seconds") from None
        else:
            raise ConfigError(
                f"--where {term!r}: use profile=P, camera=TOPIC, log=NAME, time=START..END, "
                "flagged or unreviewed"
            )
    return Where(" AND ".join(sql), unreviewed, camera)


# ------------------------------------------------------------------------------- queries
def _unit(v: np.ndarray) -> np.ndarray | None:
    v = np.asarray(v, dtype=np.float32)
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else None


def _vectors(rows: Any, column: str, mask: str) -> np.ndarray | None:
    keep = np.asarray(rows[mask].to_pylist(), dtype=bool)
    if not keep.any():
        return None
    vecs = np.asarray(rows[column].to_pylist(), dtype=np.float32)[keep]
    return _unit(vecs.mean(axis=0))


def _weight(by: By | None, weight: float, text: bool, image: bool) -> float:
    if by == "image" or (by is None and not text):
        if not image:
            raise SearchError(
                "the query has no image features (its frames were not indexed with any)"
            )
        return 1.0
    if by == "text" or (by is None and not image):
        if not text:
            raise SearchError(
                "the query has no description (its frames were unobserved): use --by image"
            )
        return 0.0
    if not (0.0 <= weight <= 1.0):
        raise ConfigError(f"--weight {weight!r}: the image share, from 0 to 1")
    if not text:
        return 1.0
    if not image:
        return 0.0
    return float(weight)


def text_query(text: str) -> Query:
    from logscan.detectors.text import shared_encoder

    vec = _unit(shared_encoder().encode([text])[0])
    return Query(label=f"“{text}”", text=vec, weight=0.0, source={"text": text})


def like_query(spec: str, runs: Sequence[RunIndex], by: By | None, weight: float) -> Query:
    """``RUN:N`` (interval N of a run, or its ``iv-…`` id) or ``LOG@SECONDS`` (a moment)."""
    cols = [*_SCALARS, TEXT_COLUMN, IMAGE_COLUMN]
    if "@" in spec:
        log, _, when = spec.rpartition("@")
        try:
            t = float(when.rstrip("s"))
        except ValueError:
            raise ConfigError(
                f"--like {spec!r}: LOG@TIME takes the time in seconds from the log's start"
            ) from None
        matches = [(r, log) for r in runs if r.index.count(f"log = {quote(log)}")]
        if (
            not matches
        ):  # a name's tail: "strange_object_01.mcap" for "drive/strange_object_01.mcap"
            tail = f"log LIKE {quote('%/' + log.lstrip('/').replace('%', '').replace('_', '?'))}"
            for r in runs:
                names = set(r.index.rows(tail.replace("?", "_"), ["log"])["log"].to_pylist())
                matches += [(r, n) for n in sorted(names) if n.endswith("/" + log.lstrip("/"))]
        if len(matches) != 1:
            where = (
                "none of the runs searched has it"
                if not matches
                else "several runs have it: name it fully"
            )
            raise SearchError(f"--like {spec!r}: log {log!r}: {where}")
        run, name = matches[0]
        times = run.index.rows(f"log = {quote(name)}", ["topic", "t_ns", "t_s"])
        t_s = np.asarray(times["t_s"].to_pylist(), dtype=np.float64)
        i = int(np.argmin(np.abs(t_s - t)))
        topic, t_ns = str(times["topic"][i]), int(times["t_ns"][i])
        rows = run.index.rows(
            f"log = {quote(name)} AND topic = {quote(topic)} AND t_ns = {t_ns}", cols
        )
        margin = int(SELF_MARGIN_S * 1e9)
        exclude = (run.name, name, topic, t_ns - margin, t_ns + margin)
        label = f"{name} at {t_s[i]:.1f} s"
        source = {"run": str(run.dir), "log": name, "topic": topic, "t_ns": t_ns}
    else:
        run_part, colon, ref = spec.rpartition(":")
        if not colon or not run_part:
            raise ConfigError(f"--like {spec!r}: use RUN:INTERVAL or LOG@TIME")
        from logscan.review import find_interval, load_intervals

        rdir = Path(run_part).resolve()
        iv = find_interval(load_intervals(rdir), ref, rdir)
        name, topic = str(iv["log"]), str(iv["topic"])
        start, end = int(iv["start_ns"]), int(iv["end_ns"])
        what = f"interval {int(iv['id'])} of"
        if (rdir / FIND_FILE).is_file():  # hit N of a find result: that moment of its source run
            hit = _hit(rdir, int(iv["id"]))
            what = f"hit {int(iv['id'])} of {rdir.name}, in"
            rdir, name = Path(str(hit["run_dir"])).resolve(), str(hit["log"])
        known = [r for r in runs if r.dir == rdir]
        run = known[0] if known else open_runs([rdir])[0]
        rows = run.index.rows(
            f"log = {quote(name)} AND topic = {quote(topic)} AND t_ns >= {start} AND t_ns <= {end}",
            cols,
        )
        if not rows.num_rows:
            raise SearchError(
                f"--like {spec!r}: the index of {str(rdir)!r} has no frame of that interval"
            )
        exclude = (run.name, name, topic, start, end)
        label = f"{what} {run.name} ({name})"
        source = {
            "run": str(run.dir),
            "interval": int(iv["id"]),
            "key": str(iv["key"]),
            "log": name,
        }
    text = _vectors(rows, TEXT_COLUMN, "observed")
    image = _vectors(rows, IMAGE_COLUMN, "has_image")
    w = _weight(by, weight, text is not None, image is not None)
    return Query(label, text if w < 1 else None, image if w > 0 else None, w, exclude, source)


def _hit(result: Path, rank: int) -> dict[str, Any]:
    try:
        hits = json.loads((result / FIND_FILE).read_text(encoding="utf-8"))["hits"]
        return next(h for h in hits if int(h["rank"]) == rank)
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as err:
        raise SearchError(f"{str(result / FIND_FILE)!r}: no hit {rank}: {err}") from err


# ------------------------------------------------------------------------------- search
def _and(*parts: str) -> str:
    return " AND ".join(f"({p})" for p in parts if p)


def candidates(run: RunIndex, query: Query, where: str, limit: int) -> Any:
    """The run's nearest frames to ``query`` (a pandas table with the exact ``score``)."""
    import pandas as pd
    import pyarrow as pa

    cols = [*_SCALARS, TEXT_COLUMN, IMAGE_COLUMN]
    tables = []
    if query.image is not None:
        tables.append(
            run.index.nearest(
                IMAGE_COLUMN,
                query.image,
                where=_and(where, "has_image = true"),
                limit=limit,
                columns=cols,
            )
        )
    if query.text is not None:
        tables.append(
            run.index.nearest(
                TEXT_COLUMN,
                query.text,
                where=_and(where, "observed = true"),
                limit=limit,
                columns=cols,
            )
        )
    tables = [t.select(cols) for t in tables]
    if not tables or not sum(t.num_rows for t in tables):
        return pd.DataFrame(columns=[*_SCALARS, "score", "run"])
    table = pa.concat_tables(tables)
    score = np.zeros(table.num_rows, dtype=np.float64)
    if query.image is not None:
        img = np.asarray(table[IMAGE_COLUMN].combine_chunks().flatten(), dtype=np.float32).reshape(
            table.num_rows, -1
        )
        score += query.weight * (img @ query.image)
    if query.text is not None:
        txt = np.asarray(table[TEXT_COLUMN].combine_chunks().flatten(), dtype=np.float32).reshape(
            table.num_rows, -1
        )
        score += (1.0 - query.weight) * (txt @ query.text)
    df = table.select(_SCALARS).to_pandas()
    df["score"] = score
    df["run"] = run.name
    return df.drop_duplicates(["log", "topic", "t_ns"])


def search_frames(
    runs: Sequence[RunIndex], query: Query, where: Where, *, limit: int, include_self: bool = False
) -> Any:
    """Every run's candidates, best first (the query's own span left out unless asked for)."""
    import pandas as pd

    parts = [candidates(r, query, where.for_run(r), limit) for r in runs]
    df = (
        pd.concat([p for p in parts if len(p)], ignore_index=True)
        if any(len(p) for p in parts)
        else parts[0]
    )
    if query.exclude is not None and not include_self and len(df):
        run, log, topic, start, end = query.exclude
        own = (df["run"] == run) & (df["log"] == log) & (df["topic"] == topic)
        df = df[~(own & (df["t_ns"] >= start) & (df["t_ns"] <= end))]
    return df.sort_values("score", ascending=False, kind="stable").reset_index(drop=True)
