"""``IndexSink``: the scan's frame index, written as one more output of the run.

It follows the run store's plan -> execute -> commit: each log's rows replace its old
ones as the log finishes (one atomic LanceDB commit; a killed scan keeps the logs it
finished), the manifest records per log the digest of the part its rows match once the
part is stored (:meth:`IndexSink.stored`), and at the end the rows of logs that left the
run go, the per-log writes are compacted and a large table gets its vector indexes. A
log the run reuses without opening is in the index already: the plan rescans a log the
manifest does not list at its part's digest (an index deleted, or a run scanned before
it had one), and that rescan reads the log's frames again but describes and scores
nothing new (both come from the cache).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan.outputs.sinks import FeatureSink
from logscan.records import Frame, FrameResult, Interval, SceneDescription
from logscan.search.schema import IMAGE_DIM, INDEX_FORMAT, TEXT_DIM, read_manifest, write_manifest

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from logscan.outputs.sinks import ThumbnailSink
    from logscan.search.store import FrameIndex

log = logging.getLogger("logscan")

#: Frames whose features never came are run through the backbone this many at a time.
_BATCH = 8


def identity() -> dict[str, Any]:
    """What the index's vectors come from (the manifest's ``text`` and ``image``)."""
    from logscan.detectors.features import shared_extractor
    from logscan.detectors.text import minilm_path

    return {
        "text": {"model": "all-MiniLM-L6-v2", "path": minilm_path().name, "dim": TEXT_DIM},
        "image": {**shared_extractor().identity(), "dim": IMAGE_DIM},
    }


class IndexSink(FeatureSink):
    """Writes ``RUN/index/``: a row per sampled frame with its text and image vectors."""

    def __init__(self, run_dir: Path, thumbs: ThumbnailSink | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.thumbs = thumbs
        self._features: dict[str, dict[tuple[str, int], np.ndarray]] = {}
        self._pending: dict[str, list[Frame]] = {}
        self._index: FrameIndex | None = None
        doc = read_manifest(self.run_dir)
        self._logs: dict[str, str] = dict((doc or {}).get("logs") or {})
        self._done: dict[str, tuple[Any, ...]] = {}
        #: One line per log the index could not take (run notes).
        self.notes: list[str] = []

    def indexed(self) -> Mapping[str, str]:
        """Log -> the part digest its rows match (what the plan checks before reusing a log)."""
        return dict(self._logs)

    def _table(self) -> FrameIndex:
        if self._index is None:
            from logscan.search.store import FrameIndex

            self._index = FrameIndex.create_or_open(self.run_dir)
            if not self._logs:
                self._index.keep_only(())  # rows no manifest vouches for
        return self._index

    # -- per frame ------------------------------------------------------------------
    def on_features(
        self, log: str, frames: Sequence[Frame], features: Sequence[np.ndarray]
    ) -> None:
        mine = self._features.setdefault(log, {})
        for f, v in zip(frames, features, strict=True):
            mine[(f.topic, f.t_ns)] = v

    def on_frame(self, log: str, frame: Frame, description: SceneDescription) -> None:
        if (frame.topic, frame.t_ns) in self._features.get(log, {}):
            return
        pending = self._pending.setdefault(log, [])
        pending.append(frame)
        if len(pending) >= _BATCH:
            self._extract(log)

    def _extract(self, log: str) -> None:
        """Features of frames that came without them (one backbone pass per few frames)."""
        frames = self._pending.pop(log, [])
        if not frames:
            return
        from logscan.detectors.features import shared_extractor
        from logscan.models import prepare_image

        pooled = shared_extractor().extract([prepare_image(f.image) for f in frames]).pooled
        self.on_features(log, frames, list(pooled))

    # -- per log --------------------------------------------------------------------
    def on_log_done(
        self, log: str, results: Sequence[FrameResult] | None, intervals: Sequence[Interval]
    ) -> None:
        if results is None:  # failed: its old rows go at the end (it is not in the run)
            self._pending.pop(log, None)
            self._features.pop(log, None)
            return
        from logscan.errors import LogscanError

        try:
            self._extract(log)
        except (LogscanError, OSError, ValueError, RuntimeError) as err:
            self.notes.append(f"{log}: not in the frame index ({type(err).__name__}: {err})")
            self._features.pop(log, None)
            return
        thumbs = {k: rel for k, (rel, _) in self.thumbs.written(log).items()} if self.thumbs else {}
        self._done[log] = (tuple(results), tuple(intervals), self._features.pop(log, {}), thumbs)

    def stored(self, log: str, profile: str, digest: str | None) -> None:
        """``log`` (scanned with ``profile``) is stored as a part with ``digest`` (``None``: not
        stored, so the next scan asks again): its rows replace its old ones, and the manifest
        vouches for them at that digest."""
        done = self._done.pop(log, None)
        if done is None:
            return
        from logscan.detectors.text import shared_encoder
        from logscan.errors import LogscanError
        from logscan.search.rows import log_rows

        self._logs.pop(log, None)
        try:
            results, intervals, features, thumbs = done
            rows = log_rows(
                log, profile, results, intervals, features, thumbs, shared_encoder().encode
            )
            self._table().replace_log(log, rows)
        except (LogscanError, OSError, ValueError, RuntimeError) as err:
            self.notes.append(f"{log}: not in the frame index ({type(err).__name__}: {err})")
            self._manifest()
            return
        if digest:
            self._logs[log] = digest
        self._manifest()

    def _manifest(self) -> None:
        write_manifest(self.run_dir, {"format": INDEX_FORMAT, **identity(), "logs": self._logs})

    # -- per run --------------------------------------------------------------------
    def on_run_done(
        self, run_dir: Path, frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]
    ) -> None:
        logs = set(frames["log"].astype(str)) if "log" in frames.columns else set()
        table = self._table()
        gone = table.keep_only(logs)
        for name in gone:
            self._logs.pop(name, None)
        self._logs = {k: v for k, v in self._logs.items() if k in logs}
        table.optimize()
        self._manifest()
        missing = sorted(logs - set(self._logs))
        if missing:
            log.warning(
                "frame index: %d log(s) not indexed (%s); the next scan of this run adds them",
                len(missing),
                ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else ""),
            )


__all__ = ["IndexSink", "identity"]
