"""Per-log incremental scanning: a log that did not change is not opened again.

Every log a scan finishes is stored in the run directory as a *part*
(``parts/<slug>/``: ``results.parquet`` with its thumbnail column, then
``part.json`` with its intervals, stats and meta, each written atomically;
``part.json`` is the commit record). The next scan of the same run directory
reuses a part, with the log's recording and thumbnails, without opening the log
(its rows are the stored table, joined into the run's tables as they are), when

* the log's cheap content fingerprint (:func:`log_fingerprint`: size, mtime and a
  hash of the first and last 64 KiB of each of its files, where an MCAP keeps its
  summary and a bag its index) is unchanged, and
* the scan settings (:func:`settings_key`: the config minus where and how fast it
  runs, logscan's version, and a fingerprint of the detectors' source: the
  ``--models`` bundle files, or the nominal logs they are fitted on) are unchanged,
* and the recording and thumbnails it lists are still there.

A changed log, or one whose part is missing or unreadable, is scanned again; a
changed setting rescans every log. A log whose LLM verdicts failed is not stored
(the next scan asks again). Logs that left the tree leave the run: their part,
recording, thumbnails and report page are deleted. Since parts are written as
each log finishes, a scan that crashed resumes with the logs it had finished.
Counters go to ``run.json["incremental"]`` and the summary (``logs_reused``,
``logs_rescanned``, ``logs_removed``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan import __version__
from logscan._io import atomic_write_text, sha256_file
from logscan.outputs._names import slug
from logscan.outputs.page_keys import WORK_COUNTERS
from logscan.pipeline.fingerprint import EDGE_BYTES, files_of, log_fingerprint
from logscan.pipeline.records import (
    LogOutcome,
    LogResult,
    LogSkipped,
    LogStats,
    stats_from_json,
    stats_to_json,
)
from logscan.versions import detector_versions

if TYPE_CHECKING:
    import pandas as pd

    from logscan.outputs.sinks import ThumbnailSink
    from logscan.pipeline.context import ScanContext

log = logging.getLogger("logscan")

PARTS_DIR = "parts"
#: Bumped when a part's layout changes (older parts are then rescanned).
PART_FORMAT = 3
#: Config keys that change where or how fast a scan runs, never its results.
VOLATILE_KEYS = frozenset(
    {
        "executor",
        "ray_address",
        "index",
        "cache",
        "llm.concurrency",
        "llm.keep_going",
        "llm.capabilities_ttl_s",
    }
)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def models_fingerprint(ctx: ScanContext, nominal: Path | None) -> str:
    """What the detectors are built from: the ``--models`` bundle files, else the nominal logs."""
    from logscan.logs import find_logs

    h = hashlib.sha256()
    models = ctx.config.models
    if models:
        root = Path(models)
        for f in files_of(root) if root.exists() else []:
            st = f.stat()
            h.update(f"{f.relative_to(root).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
        return "models:" + h.hexdigest()
    if nominal is None:
        return "none"
    for p in find_logs(nominal):
        h.update(f"{p.relative_to(nominal).as_posix()}\0{log_fingerprint(p)}\0".encode())
    return "nominal:" + h.hexdigest()


def settings_key(ctx: ScanContext, nominal: Path | None) -> str:
    """The fingerprint of everything besides the log that a log's results depend on."""
    cfg = {k: v for k, v in _flatten(ctx.config.to_dict()).items() if k not in VOLATILE_KEYS}
    doc = {
        "version": __version__,
        "part_format": PART_FORMAT,
        "config": cfg,
        "describer": ctx.describer.fingerprint,  # its rules' versions (RELATIONS_VERSION, ...)
        "detectors": detector_versions(d for ds in ctx.settings.detectors.values() for d in ds),
        "models": models_fingerprint(ctx, nominal),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class StoredLog:
    """A reused log: its result as stored, and where its rows of the results table are.

    The frames stay a table (:meth:`table`, with the ``thumb`` column, read on first
    use): a rescan joins the reused logs' tables, or takes the run's own table when it
    was made of exactly these parts (``digest``), and never rebuilds their frame
    results, so ``result.results`` is empty; its intervals, stats and meta are whole.
    """

    result: LogResult
    table_path: Path
    #: sha256 of the part's ``results.parquet`` (checked when the part was planned).
    digest: str
    detectors: Mapping[str, Any]
    models: tuple[str, ...]
    recording: str | None

    def table(self) -> pd.DataFrame:
        """The log's rows of the results table, as stored."""
        from logscan.outputs.tables import check_results_columns, read_parquet

        frames = read_parquet(self.table_path)
        check_results_columns(frames)
        if "thumb" not in frames.columns:
            frames["thumb"] = ""
        return frames

    def outcome(self) -> LogOutcome:
        return LogOutcome(self.result.name, self.result, None, self.result.stats)


@dataclass
class Plan:
    """Which logs a scan reuses, which it scans, and which left the run."""

    reused: dict[str, StoredLog] = field(default_factory=dict)
    #: Unchanged logs skipped by the last scan for a stated reason (not opened again).
    skipped: dict[str, LogOutcome] = field(default_factory=dict)
    scan_paths: list[Path] = field(default_factory=list)
    scan_names: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    #: One line per reused part that could not be used, and why (the log is rescanned).
    notes: list[str] = field(default_factory=list)

    def next_interval_id(self) -> int:
        """The first interval id free beside the reused logs' (which keep theirs: the report's numbers stay)."""
        return 1 + max(
            (iv.id for st in self.reused.values() for iv in st.result.intervals), default=-1
        )

    def detectors(self) -> dict[str, dict[str, Any]]:
        """``run.json["detectors"]`` entries (detector -> profile -> entry) of the reused logs."""
        out: dict[str, dict[str, Any]] = {}
        for st in self.reused.values():
            for profile, dets in st.detectors.items():
                for d, entry in dets.items():
                    out.setdefault(d, {}).setdefault(profile, entry)
        return out

    def recordings(self) -> dict[str, str]:
        return {n: st.recording for n, st in self.reused.items() if st.recording}

    def models(self) -> list[str]:
        return list(dict.fromkeys(m for st in self.reused.values() for m in st.models))

    def counters(self) -> dict[str, Any]:
        return {
            "logs_reused": len(self.reused),
            "logs_skipped_unchanged": len(self.skipped),
            "logs_rescanned": len(self.scan_names),
            "logs_removed": len(self.removed),
            "removed": list(self.removed),
        }


def reused_stats(stats: LogStats) -> LogStats:
    """A reused log's stats: its results counted, the work it cost once not counted again."""
    zeros: dict[str, Any] = dict.fromkeys(WORK_COUNTERS, 0)
    return dataclasses.replace(stats, **zeros)


class PartStore:
    """The per-log parts of one run directory."""

    def __init__(
        self,
        run_dir: Path,
        key: str,
        *,
        thumbs: ThumbnailSink | None = None,
        recordings: bool = False,
        indexed: Mapping[str, str] | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.key = key
        self.thumbs = thumbs
        self.recordings = recordings
        #: Log -> part digest the run's frame index holds rows of (``None``: no index kept).
        self.indexed = indexed
        self._fingerprints: dict[str, str] = {}
        self._paths: dict[str, Path] = {}
        self._digests: dict[str, str] = {}
        self._tables: dict[str, pd.DataFrame] = {}

    @property
    def root(self) -> Path:
        return self.run_dir / PARTS_DIR

    def part_dir(self, name: str) -> Path:
        return self.root / slug(name)

    # -- planning ---------------------------------------------------------------------
    def plan(self, paths: Sequence[Path], names: Sequence[str]) -> Plan:
        """Fingerprint every log; reuse the parts that match, list the logs that left."""
        out = Plan()
        for path, name in zip(paths, names, strict=True):
            self._paths[name] = path
            try:
                self._fingerprints[name] = log_fingerprint(path)
            except OSError as err:  # the scan reports the unreadable log
                out.notes.append(f"{name}: not fingerprinted ({err}): scanned")
                self._fingerprints[name] = ""
            stored = self._load(name, self._fingerprints[name], out.notes)
            if stored is None:
                out.scan_paths.append(path)
                out.scan_names.append(name)
            elif isinstance(stored, LogOutcome):
                out.skipped[name] = stored
            else:
                out.reused[name] = stored
        out.removed = sorted(set(self._stored_names()) - set(names))
        return out

    def _stored_names(self) -> Iterable[str]:
        if not self.root.is_dir():
            return []
        names = []
        for meta in self.root.glob("*/part.json"):
            try:
                names.append(str(json.loads(meta.read_text(encoding="utf-8"))["name"]))
            except (OSError, ValueError, KeyError):
                shutil.rmtree(meta.parent, ignore_errors=True)  # a broken part is no part
        return names

    def _load(self, name: str, fingerprint: str, notes: list[str]) -> StoredLog | LogOutcome | None:
        from logscan.outputs.interval_records import intervals_from_json

        d = self.part_dir(name)
        meta_path = d / "part.json"
        if not fingerprint or not meta_path.is_file():
            return None
        try:
            doc = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            notes.append(f"{name}: stored part unreadable ({err}): rescanned")
            return None
        if doc.get("name") != name or doc.get("format") != PART_FORMAT:
            return None
        if doc.get("fingerprint") != fingerprint or doc.get("settings") != self.key:
            return None
        if "skipped" in doc:  # an unchanged log the last scan skipped: skipped again, unopened
            try:
                skip = LogSkipped(str(doc["skipped"]["kind"]), str(doc["skipped"]["reason"]))
            except (KeyError, TypeError, ValueError):
                return None
            return LogOutcome.skipped(name, skip)
        rec = doc.get("recording")
        if self.recordings and (not rec or not (self.run_dir / rec).is_file()):
            return None  # the recording is gone (or recordings were off): scan again
        try:  # a part damaged on disk is rescanned, never trusted
            intervals = intervals_from_json(doc["intervals"])
            digest = sha256_file(d / "results.parquet")
        except Exception as err:
            notes.append(f"{name}: stored part unreadable ({type(err).__name__}: {err}): rescanned")
            return None
        if digest != doc.get("results_sha256"):
            notes.append(
                f"{name}: stored part unreadable (its results table changed on disk): rescanned"
            )
            return None
        if self.indexed is not None and self.indexed.get(name) != digest:
            notes.append(f"{name}: not in the run's frame index: read again to add it")
            return None
        thumbs = doc.get("thumbs")
        if self.thumbs is not None and (
            thumbs is None
            or len(thumbs) != doc.get("n_frames")
            or any(not t or not (self.run_dir / str(t)).is_file() for t in thumbs)
        ):
            return None  # thumbnails missing (or were off): scan again
        result = LogResult(
            name=name,
            profile=str(doc["profile"]),
            results=(),
            intervals=tuple(intervals),
            stats=reused_stats(stats_from_json(doc.get("stats", {}))),
            meta=dict(doc.get("meta", {})),
            llm_mode=doc.get("llm_mode"),
        )
        self._digests[name] = digest
        return StoredLog(
            result,
            d / "results.parquet",
            digest,
            dict(doc.get("detectors", {})),
            tuple(doc.get("models", ())),
            rec if self.recordings else None,
        )

    # -- storing ----------------------------------------------------------------------
    def save(
        self,
        outcome: LogOutcome,
        *,
        detectors: Mapping[str, Any],
        models: Sequence[str],
        recording: str | None,
    ) -> bool:
        """Store a finished log's part (not a failed log, nor one whose LLM verdicts failed)."""
        from logscan.outputs.interval_records import intervals_json
        from logscan.outputs.part_tables import log_table, thumbs_of
        from logscan.outputs.tables import write_parquet

        res = outcome.result
        name = outcome.name
        if name not in self._fingerprints or not self._fingerprints[name]:
            return False
        if outcome.state == "skipped":
            self.remove([name])  # what it had when it was scanned (a part, pages) goes
            doc_skip = {
                "format": PART_FORMAT,
                "name": name,
                "fingerprint": self._fingerprints[name],
                "settings": self.key,
                "skipped": {"kind": outcome.skip_kind, "reason": outcome.skip_reason},
            }
            atomic_write_text(self.part_dir(name) / "part.json", json.dumps(doc_skip, indent=1))
            return True
        if res is None:
            return False
        st = res.stats
        if st.llm_failed or st.llm_skipped_by_breaker or st.llm_breaker:
            self.drop(name)  # the next scan asks the LLM again
            return False
        d = self.part_dir(name)
        stale = self._old_thumbs(name)
        (d / "part.json").unlink(missing_ok=True)  # uncommitted while its tables change
        frames = log_table(res.results, self.thumbs)
        if "thumb" in frames.columns:
            stale -= set(frames["thumb"])
        self._delete_thumbs(stale)  # frames the log no longer has
        write_parquet(frames, d / "results.parquet")
        (d / "intervals.parquet").unlink(missing_ok=True)  # parts of format 1 kept them there
        digest = sha256_file(d / "results.parquet")
        doc = {
            "format": PART_FORMAT,
            "name": name,
            "fingerprint": self._fingerprints[name],
            "settings": self.key,
            "profile": res.profile,
            "stats": stats_to_json(st),
            "meta": dict(res.meta),
            "llm_mode": dict(res.llm_mode) if res.llm_mode else None,
            "detectors": dict(detectors),
            "models": list(models),
            "recording": recording,
            "intervals": intervals_json(res.intervals),
            "results_sha256": digest,
            "n_frames": len(frames),
            "thumbs": thumbs_of(frames),
        }
        atomic_write_text(d / "part.json", json.dumps(doc, indent=1, default=str))
        self._digests[name] = digest
        self._tables[name] = frames
        return True

    def take_table(self, name: str) -> pd.DataFrame | None:
        """The results table :meth:`save` wrote for ``name`` in this scan (handed over once,
        so the run's table is not built a second time), else ``None``."""
        return self._tables.pop(name, None)

    def digest(self, name: str) -> str | None:
        """sha256 of ``name``'s stored results table (reused or saved by this scan), if any."""
        return self._digests.get(name)

    def drop(self, name: str) -> None:
        shutil.rmtree(self.part_dir(name), ignore_errors=True)

    def _old_thumbs(self, name: str) -> set[str]:
        """The thumbnails the stored part of ``name`` lists (empty when none is readable)."""
        import pandas as pd

        path = self.part_dir(name) / "results.parquet"
        try:
            col = pd.read_parquet(path, columns=["thumb"])["thumb"]
        except Exception:  # no part, or one without thumbnails
            return set()
        return {str(t) for t in col if isinstance(t, str) and t}

    def _delete_thumbs(self, rels: Iterable[str]) -> None:
        parents = set()
        for rel in rels:
            p = self.run_dir / rel
            p.unlink(missing_ok=True)
            parents.add(p.parent)
        for parent in parents:
            with contextlib.suppress(OSError):
                parent.rmdir()  # only once empty

    # -- logs that left the run ---------------------------------------------------------
    def remove(self, names: Iterable[str]) -> None:
        """Delete the parts, recordings, thumbnails and report pages of logs no longer scanned."""
        from logscan.outputs._names import log_page_relpath
        from logscan.outputs.sinks import recording_relpath

        for name in names:
            self._delete_thumbs(self._old_thumbs(name))
            self.drop(name)
            (self.run_dir / recording_relpath(name)).unlink(missing_ok=True)
            (self.run_dir / log_page_relpath(name)).unlink(missing_ok=True)


__all__ = ["EDGE_BYTES", "PARTS_DIR", "PartStore", "Plan", "StoredLog", "log_fingerprint",
           "models_fingerprint", "reused_stats", "settings_key"]  # fmt: skip
