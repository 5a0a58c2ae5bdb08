"""The run store: what a run directory knows of work already done, plan -> execute -> commit.

Work is already done at three levels, each keyed by content:

* **stage results** (a frame's description, a detector's score, an LLM answer) live in
  the content-keyed :class:`~logscan.cache.Cache`, which every stage reaches through
  :func:`~logscan.pipeline.cached.cached_map`;
* **logs**: a log whose content fingerprint and the scan settings are unchanged is not
  opened again; its stored part (:mod:`~logscan.pipeline.incremental`) is its outcome;
* **outputs**: when every log was reused or skipped and the run's inputs are unchanged,
  the tables and report are kept as they are (:mod:`~logscan.pipeline.uptodate`).

:class:`RunStore` is the one face of the last two: :meth:`RunStore.plan` says which logs
need scanning, :meth:`RunStore.save` keeps each log as it finishes (so a crashed scan
resumes), :meth:`RunStore.outcomes` puts every log's outcome in the tree's order, and
:meth:`RunStore.commit` keeps or writes the run's outputs and vouches for them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan.pipeline import uptodate
from logscan.pipeline.incremental import PartStore, Plan
from logscan.pipeline.records import LogOutcome, LogResult
from logscan.pipeline.run import Run

if TYPE_CHECKING:
    import pandas as pd

    from logscan.outputs.sinks import OutputSink, ThumbnailSink


@dataclass(frozen=True)
class _OutputsKey:
    """What the run's outputs are written from, and the pages it vouches for."""

    key: str
    pages: tuple[str, ...]


class RunStore:
    """Per-log freshness and output freshness of one run directory (see the module doc)."""

    def __init__(
        self,
        run_dir: Path,
        settings_key: str,
        *,
        thumbs: ThumbnailSink | None,
        recordings: bool,
        report: bool,
        indexed: Mapping[str, str] | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.thumbs = thumbs
        self.report = report
        self.parts = PartStore(
            self.run_dir, settings_key, thumbs=thumbs, recordings=recordings, indexed=indexed
        )

    # -- plan ---------------------------------------------------------------------------
    def plan(self, paths: Sequence[Path], names: Sequence[str]) -> Plan:
        """Which logs are reused, skipped unchanged, scanned, and gone (none is opened)."""
        return self.parts.plan(paths, names)

    # -- execute ------------------------------------------------------------------------
    def save(
        self,
        outcome: LogOutcome,
        *,
        detectors: Mapping[str, Any],
        models: Sequence[str],
        recording: str | None,
    ) -> None:
        """Keep a finished log (a scanned or a skipped one; a failed log is asked again:
        :meth:`PartStore.save` stores no part for it)."""
        self.parts.save(outcome, detectors=detectors, models=models, recording=recording)

    def outcomes(
        self, plan: Plan, fresh: Sequence[LogOutcome], names: Sequence[str]
    ) -> list[LogOutcome]:
        """Every log's outcome in the tree's order; the logs that left the tree leave the run."""
        self.parts.remove(plan.removed)
        kept: dict[str, LogOutcome] = {n: st.outcome() for n, st in plan.reused.items()}
        kept.update(plan.skipped)
        kept.update((o.name, o) for o in fresh)
        return [kept[n] for n in names if n in kept]

    # -- commit -------------------------------------------------------------------------
    def commit(
        self,
        plan: Plan,
        outcomes: Sequence[LogOutcome],
        meta: dict[str, Any],
        sinks: Sequence[OutputSink],
        n_logs: int,
    ) -> Run:
        """Keep the run's outputs where nothing they depend on changed, else write them
        through ``sinks``; then vouch for them (``parts/run-key``) and return the run.

        ``n_logs`` is how many logs the tree holds: a scan stopped early (the LLM endpoint
        failed for good) has fewer outcomes, and its outputs are not vouched for."""
        done = [o.result for o in outcomes if o.result is not None]
        stored = self._stored(done)
        key = self._outputs_key(outcomes, stored, meta) if len(outcomes) == n_logs else None
        unchanged = len(plan.reused) + len(plan.skipped) == n_logs
        if key is not None and unchanged and uptodate.is_current(self.run_dir, key.key, key.pages):
            meta["incremental"]["outputs_kept"] = True  # (not a key input: scan activity)
            uptodate.restamp(self.run_dir, key.key, key.pages, meta)
            return Run(self.run_dir, meta=meta)  # the tables are read if asked for
        meta["incremental"]["outputs_kept"] = False
        uptodate.invalidate(self.run_dir)
        frames_df, intervals_df = self._tables(plan, done, stored)
        for sink in sinks:
            sink.on_run_done(self.run_dir, frames_df, intervals_df, meta)
        if key is not None:
            uptodate.commit(self.run_dir, key.key, key.pages)
        frames_df.attrs.clear()  # written with the table; pandas would copy it into every column
        return Run(self.run_dir, frames_df, intervals_df, meta)

    def _stored(self, done: Sequence[LogResult]) -> list[tuple[str, str]]:
        """``(log, digest of its stored results table)`` of every scanned log that has a part."""
        digests = [(res.name, self.parts.digest(res.name)) for res in done]
        return [(n, d) for n, d in digests if d is not None]

    def _outputs_key(
        self,
        outcomes: Sequence[LogOutcome],
        stored: Sequence[tuple[str, str]],
        meta: Mapping[str, Any],
    ) -> _OutputsKey | None:
        """The key of the outputs, where every log is stored (scanned or skipped, none failed)."""
        from logscan.outputs._names import report_pages

        scanned = [o.name for o in outcomes if o.state == "scanned"]
        if not outcomes or len(stored) != len(scanned):
            return None
        if any(o.state == "failed" for o in outcomes):
            return None
        pages = tuple(report_pages(scanned)) if self.report else ()
        return _OutputsKey(uptodate.run_key(self.run_dir, self.parts.key, stored, meta), pages)

    def _tables(
        self, plan: Plan, done: Sequence[LogResult], stored: Sequence[tuple[str, str]]
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The run's results and intervals tables, joined from the logs' parts."""
        from logscan.outputs.part_tables import (
            PARTS_ATTR,
            concat_results,
            log_table,
            reusable_run_table,
        )
        from logscan.outputs.tables import intervals_frame

        frames_df = None
        if len(stored) == len(done) and all(res.name in plan.reused for res in done):
            frames_df = reusable_run_table(self.run_dir, stored)  # nothing changed
        if frames_df is None:
            tables = []  # per log, in the tree's order: a reused log's stored rows as they are
            for res in done:
                if res.name in plan.reused:
                    tables.append(plan.reused[res.name].table())
                    continue
                table = self.parts.take_table(res.name)  # as its part was written, if it was
                if table is None:
                    table = log_table(res.results, self.thumbs)
                if "thumb" not in table.columns:
                    table["thumb"] = [""] * len(table)
                tables.append(table)
            frames_df = concat_results(tables)
            if not len(frames_df) and "thumb" in frames_df.columns:
                frames_df = frames_df.drop(columns=["thumb"])
        frames_df.attrs.clear()
        if len(stored) == len(done):  # the next scan takes this table as it is, if no part changes
            frames_df.attrs[PARTS_ATTR] = [list(p) for p in stored]
        intervals_df = intervals_frame([iv for res in done for iv in res.intervals])
        return frames_df, intervals_df


__all__ = ["RunStore"]
