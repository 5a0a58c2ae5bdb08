"""Review verdicts on flagged intervals, kept in ``RUN/reviews.json``.

A reviewer *accepts* an interval (benign after all: nominal data) or
*confirms* it (a real anomaly); an interval without a verdict is *open*.
Verdicts are keyed by :func:`interval_key` — the log, camera and start/end
time — not by the interval's row number, so a rescan that leaves an interval
as it was keeps its verdict, and one that changes it reopens it. Writes are
atomic and serialised with a lock file, so two reviewers cannot lose each
other's verdicts.
"""

from __future__ import annotations

import getpass
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from logscan._io import atomic_write_text
from logscan.errors import LogscanError
from logscan.records import interval_key

if TYPE_CHECKING:
    import pandas as pd

REVIEWS_FILE = "reviews.json"
VERSION = 1
Verdict = Literal["accepted", "confirmed"]
VERDICTS: tuple[Verdict, ...] = ("accepted", "confirmed")
STATES = ("open", "accepted", "confirmed")


class ReviewError(LogscanError):
    """A verdict could not be stored, or ``reviews.json`` could not be read."""


@dataclass(frozen=True)
class Review:
    """One verdict on one interval (the interval is kept so the verdict outlives a rescan)."""

    key: str
    verdict: Verdict
    by: str
    at: str
    log: str
    topic: str
    start_ns: int
    end_ns: int
    interval_id: int
    note: str = ""
    #: Earlier verdicts on the same interval, oldest first (``verdict``, ``by``, ``at``, ``note``).
    history: tuple[Mapping[str, Any], ...] = field(default_factory=tuple)

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["history"] = [dict(h) for h in self.history]
        del d["key"]
        return d


def reviewer() -> str:
    """Who is reviewing: ``$USER``, else the login name, else ``unknown``."""
    user = os.environ.get("USER")
    if user:
        return user
    try:
        return getpass.getuser()
    except (OSError, KeyError, ImportError):
        return "unknown"


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _from_json(key: str, d: Mapping[str, Any]) -> Review:
    verdict = d.get("verdict")
    if verdict not in VERDICTS:
        raise ValueError(f"interval {key!r} has verdict {verdict!r}, expected one of {VERDICTS}")
    return Review(
        key=key,
        verdict=verdict,
        by=str(d.get("by", "")),
        at=str(d.get("at", "")),
        log=str(d["log"]),
        topic=str(d["topic"]),
        start_ns=int(d["start_ns"]),
        end_ns=int(d["end_ns"]),
        interval_id=int(d.get("interval_id", -1)),
        note=str(d.get("note") or ""),
        history=tuple(dict(h) for h in d.get("history") or () if isinstance(h, Mapping)),
    )


def load_reviews(run_dir: Path | str) -> dict[str, Review]:
    """The run's verdicts by interval key (``{}`` when nobody has reviewed it yet)."""
    path = Path(run_dir) / REVIEWS_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, Mapping) or not isinstance(data.get("reviews"), Mapping):
            raise ValueError("no 'reviews' mapping")
        return {str(k): _from_json(str(k), v) for k, v in data["reviews"].items()}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReviewError(f"{str(path)!r}: cannot read the review verdicts: {err}") from err


def save_reviews(run_dir: Path | str, reviews: Mapping[str, Review]) -> Path:
    """Write all verdicts atomically; return the file's path."""
    path = Path(run_dir) / REVIEWS_FILE
    data = {
        "version": VERSION,
        "reviews": {k: reviews[k].as_json() for k in sorted(reviews)},
    }
    atomic_write_text(path, json.dumps(data, indent=2, ensure_ascii=False) + "\n")
    return path


@contextmanager
def _locked(run_dir: Path) -> Iterator[None]:
    """Serialise read-modify-write of ``reviews.json`` between processes (POSIX only)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: atomic writes only
        yield
        return
    lock = run_dir / ".reviews.lock"
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def load_intervals(run_dir: Path | str) -> pd.DataFrame:
    """The run's intervals table, with a ``key`` column of stable ids."""
    import pandas as pd

    run_dir = Path(run_dir)
    path = run_dir / "intervals.parquet"
    if not path.is_file():
        raise ReviewError(f"{str(run_dir)!r}: not a logscan run directory (no intervals.parquet)")
    try:
        df = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise ReviewError(f"{str(path)!r}: cannot read the intervals: {err}") from err
    return with_keys(df)


def with_keys(intervals: pd.DataFrame) -> pd.DataFrame:
    """A copy of an intervals table with a ``key`` column of stable ids."""
    import pandas as pd

    out = intervals.copy()
    out["key"] = pd.Series(
        [
            interval_key(str(r["log"]), str(r["topic"]), int(r["start_ns"]), int(r["end_ns"]))
            for r in intervals.to_dict("records")
        ],
        index=intervals.index,
        dtype=object,
    )
    return out


def find_interval(intervals: pd.DataFrame, ref: str | int, run_dir: Path | str) -> dict[str, Any]:
    """The interval ``ref`` names: its number in this run (``3``) or its stable id (``iv-…``)."""
    text = str(ref).strip()
    if text.lstrip("-").isdigit():
        hit = intervals[intervals["id"].astype(int) == int(text)]
    else:
        key = text if text.startswith("iv-") else f"iv-{text}"
        hit = intervals[intervals["key"] == key]
    if not len(hit):
        known = (
            f"this run has intervals {int(intervals['id'].min())}–{int(intervals['id'].max())}"
            if len(intervals)
            else "this run has no intervals"
        )
        raise ReviewError(f"{str(run_dir)!r}: no interval {text!r} ({known})")
    return dict(hit.iloc[0].to_dict())


def set_verdict(
    run_dir: Path | str,
    ref: str | int,
    verdict: Verdict | None,
    *,
    note: str = "",
    by: str | None = None,
    at: str | None = None,
) -> tuple[dict[str, Any], Review | None]:
    """Store ``verdict`` (``None``: reopen) on interval ``ref``; return the interval and its review.

    The earlier verdict, if any, moves to the review's ``history``.
    """
    run_dir = Path(run_dir)
    if verdict is not None and verdict not in VERDICTS:
        raise ReviewError(f"unknown verdict {verdict!r}: expected one of {', '.join(VERDICTS)}")
    iv = find_interval(load_intervals(run_dir), ref, run_dir)
    with _locked(run_dir):
        reviews = load_reviews(run_dir)
        old = reviews.pop(iv["key"], None)
        history = (
            ()
            if old is None
            else (*old.history, {k: getattr(old, k) for k in ("verdict", "by", "at", "note")})
        )
        review = None
        if verdict is not None:
            review = Review(
                key=iv["key"],
                verdict=verdict,
                by=by or reviewer(),
                at=at or _now(),
                log=str(iv["log"]),
                topic=str(iv["topic"]),
                start_ns=int(iv["start_ns"]),
                end_ns=int(iv["end_ns"]),
                interval_id=int(iv["id"]),
                note=" ".join(note.split()),
                history=history,
            )
            reviews[iv["key"]] = review
        elif old is None:
            return iv, None
        save_reviews(run_dir, reviews)
    return iv, review


def states(intervals: pd.DataFrame, reviews: Mapping[str, Review]) -> list[str]:
    """``open`` / ``accepted`` / ``confirmed`` per row of ``intervals`` (which has ``key``)."""
    return [reviews[k].verdict if k in reviews else "open" for k in intervals["key"]]


def stale(intervals: pd.DataFrame, reviews: Mapping[str, Review]) -> list[Review]:
    """Verdicts on intervals this run no longer has (a rescan changed or removed them)."""
    keys = set(intervals["key"]) if len(intervals) else set()
    return [r for k, r in sorted(reviews.items()) if k not in keys]


# --------------------------------------------------------------------------- verdicts teach
def _log_path(meta: Mapping[str, Any], log: str, run_dir: Path) -> Path:
    """Where the scanned log ``log`` of a run lies (its ``root`` joined with the log's name)."""
    if "root" not in meta:
        raise ReviewError(f"{str(run_dir)!r}: run.json names no scanned root")
    root = Path(str(meta["root"]))
    return root if root.is_file() or root.name == log else root / log


def _run_meta(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "run.json"
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError) as err:
        raise ReviewError(f"{str(path)!r}: cannot read the run: {err}") from err


def accepted_reviews(run_dir: Path | str) -> list[Review]:
    """The intervals a reviewer accepted as benign in ``run_dir`` (log, camera and times)."""
    return [r for _, r in sorted(load_reviews(run_dir).items()) if r.verdict == "accepted"]


def accepted_nominal(
    cfg: Any, runs: Sequence[Path | str], profile: str, *, warn: Callable[[str], None]
) -> tuple[list[Any], list[Any], list[str], list[str], str]:
    """The frames and descriptions of the intervals accepted in ``runs`` whose log has
    ``profile``, sampled and described as a scan with ``cfg`` sees them.

    Returns (images, observed descriptions, group per image, group per description,
    digest of what was taken). A log that is gone or unreadable is named in one line
    through ``warn`` and skipped; so is an accepted interval of which no frame is found.
    """
    from logscan.describe import context_for, describer_from_config
    from logscan.errors import LogscanError as _LogscanError
    from logscan.logs import SamplingPolicy, open_log
    from logscan.models import NominalSamples

    describer = describer_from_config(cfg.describe)
    samples = NominalSamples(hashlib.sha256(b"logscan-accepted-v1\n"), digest_states=False)
    for run in runs:
        run_dir = Path(run)
        meta = _run_meta(run_dir)
        by_log: dict[str, list[Review]] = {}
        for rev in accepted_reviews(run_dir):
            if (meta.get("logs", {}).get(rev.log) or {}).get("profile") == profile:
                by_log.setdefault(rev.log, []).append(rev)
        for log, revs in sorted(by_log.items()):
            path = _log_path(meta, log, run_dir)
            group = f"accepted:{run_dir.name}/{log}"
            try:
                with open_log(path) as lg:
                    context = context_for(lg, describer, lg.info)
                    for topic in sorted({r.topic for r in revs}):
                        spans = [(r.start_ns, r.end_ns) for r in revs if r.topic == topic]
                        frames = [
                            f
                            for f in SamplingPolicy.of(cfg).frames(lg, topic)
                            if any(a <= f.t_ns <= b for a, b in spans)
                        ]
                        if not frames:
                            warn(
                                f"{path}: no frame of {topic} in its accepted interval(s): skipped"
                            )
                            continue
                        samples.add(frames, describer.describe(frames, context), group)
            except _LogscanError as err:
                warn(f"accepted intervals of {log} ({run_dir}) not used: {err}")
    return (
        samples.images,
        samples.descriptions,
        samples.groups,
        samples.description_groups,
        samples.digest.hexdigest(),
    )


def fit_with_accepted(
    cfg: Any,
    nominal_dir: Path,
    out: Path,
    runs: Sequence[Path | str],
    *,
    notes: list[str] | None = None,
    warn: Callable[[str], None],
) -> dict[str, Path]:
    """``logscan fit`` on ``nominal_dir`` plus the accepted intervals of ``runs``: one bundle
    per profile; the bundle's fingerprint names the accepted data, so scores cached for the
    bundle fitted without it are never reused."""
    import dataclasses

    from logscan.models import NominalData, fit_models

    def extend(profile: str, data: NominalData) -> NominalData:
        images, descs, groups, desc_groups, digest = accepted_nominal(cfg, runs, profile, warn=warn)
        if not images:
            return data
        if notes is not None:
            notes.append(
                f"{profile}: {len(images)} frame(s) of accepted intervals added to the "
                f"{len(data.images)} nominal frame(s)"
            )
        return dataclasses.replace(
            data,
            images=[*data.images, *images],
            descriptions=[*data.descriptions, *descs],
            groups=[*data.groups, *groups],
            description_groups=[*data.description_groups, *desc_groups],
            fingerprint=hashlib.sha256(f"{data.fingerprint}+{digest}".encode()).hexdigest(),
        )

    written = fit_models(cfg, nominal_dir, out, notes, extend=extend)
    if not written:
        raise ReviewError(f"{str(nominal_dir)!r}: no nominal logs with a camera found")
    return written


__all__ = [
    "REVIEWS_FILE",
    "STATES",
    "VERDICTS",
    "Review",
    "ReviewError",
    "accepted_nominal",
    "accepted_reviews",
    "find_interval",
    "fit_with_accepted",
    "interval_key",
    "load_intervals",
    "load_reviews",
    "reviewer",
    "save_reviews",
    "set_verdict",
    "stale",
    "states",
    "with_keys",
]
