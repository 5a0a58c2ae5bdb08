"""The frame index of one run: a LanceDB table, written per log, searched by vector.

LanceDB is embedded (no server), stores the table in the Lance columnar format (one
folder of data files, deletion files and versioned manifests: every write is one atomic
commit, so a scan killed mid-way leaves the last committed version) and answers a
vector search with a SQL filter applied before the nearest neighbours are chosen
(``prefilter``). A table under :data:`ANN_MIN_ROWS` rows is searched exactly (a flat scan
of float32 vectors takes milliseconds there); a larger one gets an IVF index per vector
column (:func:`build_ann`), and rows added after it are searched exactly beside it until
:meth:`FrameIndex.optimize` folds them in.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from logscan.search.schema import (
    IMAGE_COLUMN,
    TABLE,
    TEXT_COLUMN,
    SearchError,
    index_dir,
    read_manifest,
    schema,
)

#: From this many rows a vector column gets an ANN index (below it, exact search is fast).
ANN_MIN_ROWS = 20_000
#: IVF partitions per row (a partition holds about this many rows), and the probes a search
#: reads: measured by ``bench/find.py`` (recall@10 against exact search).
ROWS_PER_PARTITION = 1_000
MAX_PARTITIONS = 1_024
SAMPLE_RATE = 16
KMEANS_ITERATIONS = 10
NPROBES = 32
#: Candidates re-ranked on the full float32 vectors, per result asked for (at most), and
#: about how many a search re-ranks in all.
REFINE_FACTOR = 40
REFINED_ROWS = 400


def quote(value: str) -> str:
    """``value`` as a SQL string literal (the filters' log names, cameras, keys)."""
    return "'" + str(value).replace("'", "''") + "'"


def _quiet() -> None:
    # Lance logs a deprecation line per search that selects columns; errors still show.
    os.environ.setdefault("LANCE_LOG", "error")


def build_ann(table: Any, column: str, rows: int) -> None:
    """An IVF index with RaBitQ-quantised (1 bit a dimension) vectors on ``column``, replacing
    any older one; a search re-ranks its candidates on the stored float32 vectors.

    Centroids are trained on :data:`SAMPLE_RATE` rows per partition in
    :data:`KMEANS_ITERATIONS` rounds (LanceDB's defaults, 256 and 50, took minutes more on
    two cores for no recall ``bench/find.py`` could see). RaBitQ, not int8 scalar
    quantisation: an IVF-SQ search here cost about 28 ms per partition probed on
    1280-d vectors, an IVF-RQ one under 1 ms (``bench/find.py``, docs/search.md)."""
    from lancedb.index import IvfRq

    parts = max(16, min(MAX_PARTITIONS, rows // ROWS_PER_PARTITION))
    config = IvfRq(
        distance_type="dot",
        num_partitions=parts,
        sample_rate=SAMPLE_RATE,
        max_iterations=KMEANS_ITERATIONS,
    )
    table.create_index(column, config=config, replace=True)


def refine_for(limit: int) -> int:
    """How many candidates per result a search re-ranks exactly: :data:`REFINE_FACTOR` for a
    top ten, fewer for the hundreds ``find`` asks for (about :data:`REFINED_ROWS` in all)."""
    return max(2, min(REFINE_FACTOR, REFINED_ROWS // max(1, limit)))


class FrameIndex:
    """One run's ``frames`` table (see :mod:`logscan.search.schema`)."""

    def __init__(self, run_dir: Path | str, table: Any) -> None:
        self.run_dir = Path(run_dir)
        self.table = table

    # -- opening ---------------------------------------------------------------------
    @classmethod
    def create_or_open(cls, run_dir: Path | str) -> FrameIndex:
        """The run's table, made empty where there is none (a scan writing the index)."""
        _quiet()
        import lancedb

        db = lancedb.connect(str(index_dir(run_dir)))
        if TABLE in db.list_tables().tables:
            table = db.open_table(TABLE)
            if table.schema == schema():
                return cls(run_dir, table)
            db.drop_table(TABLE)  # another layout: rebuilt (the manifest lists no log)
        return cls(run_dir, db.create_table(TABLE, schema=schema()))

    @classmethod
    def open(cls, run_dir: Path | str) -> FrameIndex:
        """The run's index for queries; a one-line :class:`SearchError` naming how to build it."""
        run_dir = Path(run_dir)
        if read_manifest(run_dir) is None or not (index_dir(run_dir) / f"{TABLE}.lance").is_dir():
            raise SearchError(missing_hint(run_dir))
        _quiet()
        import lancedb

        try:
            table = lancedb.connect(str(index_dir(run_dir))).open_table(TABLE)
        except Exception as err:  # lance raises several types for a damaged table
            raise SearchError(
                f"{str(index_dir(run_dir))!r}: cannot open the frame index: {err}"
            ) from err
        return cls(run_dir, table)

    # -- writing ---------------------------------------------------------------------
    def replace_log(self, log: str, rows: Any) -> None:
        """``log``'s rows become ``rows`` (a pyarrow table of the index schema)."""
        self.table.delete(f"log = {quote(log)}")
        if rows.num_rows:
            self.table.add(rows)

    def keep_only(self, logs: Iterable[str]) -> list[str]:
        """Drop the rows of every log not in ``logs``; return the logs dropped."""
        keep = set(logs)
        present = set(self.logs())
        gone = sorted(present - keep)
        for i in range(0, len(gone), 200):
            self.table.delete("log IN (" + ", ".join(quote(x) for x in gone[i : i + 200]) + ")")
        return gone

    def logs(self) -> list[str]:
        rows = self.table.search().select(["log"]).limit(None).to_arrow()
        return sorted(set(rows["log"].to_pylist()))

    def optimize(self) -> None:
        """Compact the per-log writes, index the vectors of a large table, drop old versions."""
        from datetime import timedelta

        n = self.table.count_rows()
        indexed = {c for i in self.table.list_indices() for c in i.columns}
        if n >= ANN_MIN_ROWS:
            for column in (TEXT_COLUMN, IMAGE_COLUMN):
                if column not in indexed:
                    build_ann(self.table, column, n)
            if "log" not in indexed:  # a moment's log and a log's frames found without a scan
                from lancedb.index import BTree

                self.table.create_index("log", config=BTree())
        with warnings.catch_warnings():  # the scan is the run's one writer, and no query is open
            warnings.simplefilter("ignore", UserWarning)
            self.table.optimize(cleanup_older_than=timedelta(0))

    # -- reading ---------------------------------------------------------------------
    def count(self, where: str | None = None) -> int:
        return int(self.table.count_rows(where) if where else self.table.count_rows())

    def rows(self, where: str, columns: Sequence[str]) -> Any:
        """Every row matching ``where`` (a pyarrow table of ``columns``)."""
        return self.table.search().where(where).select(list(columns)).limit(None).to_arrow()

    def nearest(
        self, column: str, vector: Any, *, where: str | None, limit: int, columns: Sequence[str]
    ) -> Any:
        """The ``limit`` rows nearest ``vector`` by inner product on ``column``, among the rows
        ``where`` selects (filtered before the search)."""
        q = self.table.search(vector, vector_column_name=column).distance_type("dot")
        if where:
            q = q.where(where, prefilter=True)
        q = q.nprobes(NPROBES).refine_factor(refine_for(limit))
        return q.limit(limit).select([*columns, "_distance"]).to_arrow()


def missing_hint(run_dir: Path) -> str:
    """The one line a query on a run without an index prints: what to run to build it."""
    import json

    root = "LOGS"
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        root = str(json.loads((run_dir / "run.json").read_text(encoding="utf-8"))["root"])
    return (
        f"{str(run_dir)!r}: no frame index: build it by scanning into the run again "
        f"(logscan scan {root} --out {run_dir}; unchanged logs are read, not described or scored again)"
    )


__all__ = [
    "ANN_MIN_ROWS",
    "NPROBES",
    "REFINE_FACTOR",
    "FrameIndex",
    "build_ann",
    "missing_hint",
    "quote",
]
