"""Output sinks: what a scan writes, behind one protocol.

``scan_log`` streams every sampled frame to its sinks (``on_frame``) and knows
none of them by name; the executor tells them when a log is done
(``on_log_done``, with the log's results, or ``None`` when it failed) and the
run when everything is assembled (``on_run_done``). Thumbnails and the rerun
recording stream per frame; the tables and the report are written at the end.
A sink subclasses :class:`OutputSink` and overrides only the steps it needs (the
others are no-ops).
"""

from __future__ import annotations

import dataclasses
import json
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

from logscan._io import BackgroundWriter, atomic_write_text
from logscan.outputs._names import slug
from logscan.records import Frame, FrameResult, Interval, SceneDescription

if TYPE_CHECKING:  # rerun is imported only when recordings are written
    import numpy as np
    import pandas as pd

    from logscan.outputs.rerun import RecordingWriter

#: Where a log's recording lands inside the run directory.
RECORDINGS_DIR = "recordings"


def recording_relpath(log: str) -> str:
    """``recordings/<slug>.rrd``: hashed, so ``drive/a.mcap`` and ``drive_a.mcap`` never collide."""
    return f"{RECORDINGS_DIR}/{slug(log)}.rrd"


class OutputSink(Protocol):
    """Receives a scan's frames and results; writes one kind of output."""

    def on_frame(self, log: str, frame: Frame, description: SceneDescription) -> None:
        """A sampled frame of ``log`` and its description (before detectors and LLM)."""
        return None

    def on_log_done(
        self, log: str, results: Sequence[FrameResult] | None, intervals: Sequence[Interval]
    ) -> None:
        """``log`` is finished: its results and intervals, or ``None`` when it failed."""
        return None

    def on_run_done(
        self, run_dir: Path, frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]
    ) -> None:
        """The run is assembled: the results and intervals tables and ``run.json``'s content."""
        return None


class FeatureSink(OutputSink):
    """A sink that also keeps the sampled frames' backbone features (the frame index).

    The scan hands each batch's pooled features over before the batch's frames
    (:meth:`on_features`): the ones the image detectors computed for their scores where
    they share the default backbone, else cached or computed once. A frame whose features
    never came (frames replayed by a Ray driver) reaches :meth:`on_frame` without them.
    """

    def on_features(
        self, log: str, frames: Sequence[Frame], features: Sequence[np.ndarray]
    ) -> None:
        """The pooled backbone features of ``frames`` of ``log``, one vector per frame."""
        return None


class ThumbnailSink(OutputSink):
    """A small JPEG per sampled frame under ``thumbs/``; :meth:`column` names them per row.

    When a log is done, the thumbnail of each frame whose reasons name a box (the
    offending object, the region of largest reconstruction error) gets that box drawn
    in magenta, labelled with the detector and the object, over the heat map a reason
    carries (the autoencoder's reconstruction error).

    The files are written on a background thread while the scan goes on (writing a file
    durably takes longer than encoding it); every one of a log's files has
    landed, and the thread has stopped, before the log is done. A write that failed is
    raised from a later frame's ``on_frame`` (that log fails) or from ``on_log_done``
    (the scan stops, one line).
    """

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self._writer = BackgroundWriter()
        self._paths: dict[tuple[str, str, int], str] = {}
        self._widths: dict[tuple[str, str, int], int] = {}
        self._adopted: set[str] = set()

    def written(self, log: str) -> dict[tuple[str, int], tuple[str, int]]:
        """``log``'s thumbnails: ``(topic, t_ns) -> (path relative to the run, frame width)``."""
        return {
            (topic, t): (rel, self._widths[(name, topic, t)])
            for (name, topic, t), rel in self._paths.items()
            if name == log
        }

    def adopt(self, log: str, written: Mapping[tuple[str, int], tuple[str, int]]) -> None:
        """Thumbnails of ``log`` written and highlighted elsewhere (a Ray task; ``written`` as
        :meth:`written` gives them): listed here, not drawn on again when the log is done."""
        for (topic, t), (rel, width) in written.items():
            self._paths[(log, topic, t)] = rel
            self._widths[(log, topic, t)] = int(width)
        self._adopted.add(log)

    def on_frame(self, log: str, frame: Frame, description: SceneDescription) -> None:
        from logscan.outputs.thumbs import write_thumbnail

        rel = write_thumbnail(
            self.run_dir, dataclasses.replace(frame, log=log), write=self._writer.write
        )
        self._paths[(log, frame.topic, frame.t_ns)] = rel
        self._widths[(log, frame.topic, frame.t_ns)] = frame.width

    def on_log_done(
        self, log: str, results: Sequence[FrameResult] | None, intervals: Sequence[Interval]
    ) -> None:
        from logscan.outputs.thumbs import highlight_thumbnail

        self._writer.close()  # the part stored next lists these files; highlighting reads them
        if log in self._adopted:
            return
        for r in results or ():
            key = (r.log, r.topic, r.t_ns)
            boxes = {
                x.box: f"{x.detector}: {x.phrase}" if x.phrase else x.detector
                for x in r.reasons
                if x.box is not None
            }
            heat = [x.heatmap for x in r.reasons if x.heatmap is not None]
            if (boxes or heat) and key in self._paths:
                highlight_thumbnail(
                    self.run_dir, self._paths[key], list(boxes.items()), self._widths[key], heat
                )

    def column(self, results: Sequence[FrameResult]) -> list[str]:
        """The ``thumb`` column of the results table ("" for a frame without a thumbnail)."""
        return [self._paths.get((r.log, r.topic, r.t_ns), "") for r in results]


class RecordingSink(OutputSink):
    """One rerun recording per log: frames as they stream, scores and intervals at the end.

    The file appears only once its log is done (the writer writes atomically);
    a log that failed leaves no recording behind and is not listed.
    """

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self._open: dict[str, RecordingWriter] = {}
        self._done: dict[str, str] = {}
        self._adopted: set[str] = set()
        self._sources: dict[str, str] = {}  # log -> the file its video cameras are read from
        #: One line per video camera the recordings could not carry as video (run notes).
        self.notes: list[str] = []
        self._noted: set[str] = set()

    @property
    def recordings(self) -> Mapping[str, str]:
        """Log name -> recording path relative to the run directory (``run.json["rrd"]``)."""
        return MappingProxyType(self._done)

    def adopt(self, log: str, relpath: str | None) -> None:
        """``log``'s recording, written and committed elsewhere (a Ray task); ``None``: it
        has none (its scan failed there)."""
        self._adopted.add(log)
        if relpath is not None:
            self._done[log] = relpath

    def _writer(self, log: str) -> RecordingWriter:
        if log not in self._open:
            from logscan.outputs.rerun import RecordingWriter

            writer = RecordingWriter(
                self.run_dir / recording_relpath(log),
                log_name=log,
                recording_id=str(uuid.uuid4()),
                application_id="logscan",
            )
            writer.__enter__()
            self._open[log] = writer
        return self._open[log]

    def on_frame(self, log: str, frame: Frame, description: SceneDescription) -> None:
        writer = self._writer(log)
        video = frame.encoded is None and frame.encoded_format is not None
        if video and frame.topic not in writer.videos:
            self._sources[log] = frame.log
        writer.add_frame(dataclasses.replace(frame, log=log), description, None)
        if video and frame.topic not in writer.videos and log not in self._noted:
            self._noted.add(log)
            self.notes.append(
                f"{log}: camera {frame.topic}: rerun cannot carry {frame.encoded_format} video; "
                "the recording holds the sampled frames"
            )

    def _add_videos(self, log: str, writer: RecordingWriter) -> None:
        """Each video camera's own packets into the recording (read again from the log)."""
        from logscan.errors import LogscanError
        from logscan.logs.video_stream import stream_packets

        for topic in list(writer.videos):
            try:
                writer.add_video(topic, stream_packets(self._sources.get(log, log), topic))
            except LogscanError as err:
                self.notes.append(
                    f"{log}: camera {topic}: video not in the recording ({err}); its sampled "
                    "frames are in the report"
                )

    def on_log_done(
        self, log: str, results: Sequence[FrameResult] | None, intervals: Sequence[Interval]
    ) -> None:
        if log in self._adopted:
            return
        if results is None:
            writer = self._open.pop(log, None)
            if writer is not None:
                writer.__exit__(None, None, None)  # removes the unfinished file
            return
        writer = self._writer(log)
        del self._open[log]
        self._add_videos(log, writer)
        writer.finish(results, intervals)
        self._done[log] = recording_relpath(log)

    def on_run_done(
        self, run_dir: Path, frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]
    ) -> None:
        for log in list(self._open):  # a log never reported done (interrupted executor)
            self._open.pop(log).__exit__(None, None, None)


def write_run_json(run_dir: Path, meta: Mapping[str, Any]) -> None:
    """``run_dir/run.json``, atomically."""
    atomic_write_text(Path(run_dir) / "run.json", json.dumps(meta, indent=2, default=str))


class TablesSink(OutputSink):
    """``results.parquet``, ``intervals.parquet`` and ``run.json``, each written atomically."""

    def on_run_done(
        self, run_dir: Path, frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]
    ) -> None:
        from logscan.outputs.tables import write_parquet

        write_parquet(frames, run_dir / "results.parquet")
        write_parquet(intervals, run_dir / "intervals.parquet")
        write_run_json(run_dir, meta)


class ReportSink(OutputSink):
    """The HTML report (``index.html`` and one page per log)."""

    def on_run_done(
        self, run_dir: Path, frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]
    ) -> None:
        from logscan.outputs.html import write_report

        write_report(run_dir, frames, intervals, meta)


__all__ = [
    "RECORDINGS_DIR",
    "FeatureSink",
    "OutputSink",
    "RecordingSink",
    "ReportSink",
    "TablesSink",
    "ThumbnailSink",
    "recording_relpath",
    "write_run_json",
]
