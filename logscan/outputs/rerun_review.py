"""Review state in rerun: a sidecar recording beside a log's ``.rrd`` with the verdicts.

A recording is written once, by the scan; verdicts come later (``logscan review``).
Rather than rewrite the recording, each verdict rewrites ``<slug>.reviews.rrd``: the
same application and recording id, so the viewer merges it into the log's recording
when both are opened (``logscan view`` opens both). It holds one text-log entry per
interval of the log at the interval's start, under ``events/review`` (shown in the
recording's intervals view): its state, who and when, and the note.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from logscan._io import atomic_path
from logscan.errors import OutputError
from logscan.outputs.blueprint import EVENTS_ENTITY, TIMELINE
from logscan.review import Review, interval_key

REVIEW_ENTITY = f"{EVENTS_ENTITY}/review"


def review_sidecar(rrd: Path) -> Path:
    """``recordings/<slug>.rrd`` -> ``recordings/<slug>.reviews.rrd``."""
    return Path(rrd).with_suffix(".reviews.rrd")


def recording_id(rrd: Path) -> str:
    """The recording id of the (single) recording in ``rrd``."""
    try:
        stores = rr.chunk.RrdReader(Path(rrd)).recordings()
    except Exception as err:  # the reader raises several types for a damaged file
        raise OutputError(f"{str(rrd)!r}: cannot read the recording: {err}") from err
    if not stores:
        raise OutputError(f"{str(rrd)!r}: holds no recording")
    return str(stores[0].recording_id)


def review_line(iv: Mapping[str, Any], review: Review | None) -> str:
    head = f"review of interval {int(iv['id'])} ({iv['topic']})"
    if review is None:
        return f"{head}: open"
    text = f"{head}: {review.verdict} by {review.by} at {review.at}"
    return text + (f": {review.note}" if review.note else "")


def write_review_recording(
    rrd: Path, log: str, intervals: Sequence[Mapping[str, Any]], reviews: Mapping[str, Review]
) -> Path:
    """Write the sidecar of ``rrd`` with the state of every interval of ``log``; return it."""
    rid = recording_id(rrd)
    out = review_sidecar(rrd)
    mine = sorted(
        (iv for iv in intervals if str(iv["log"]) == log), key=lambda iv: int(iv["start_ns"])
    )
    try:
        with atomic_path(out) as tmp:
            rec = rr.RecordingStream("logscan", recording_id=rid)
            rec.save(tmp)
            for iv in mine:
                key = interval_key(log, str(iv["topic"]), int(iv["start_ns"]), int(iv["end_ns"]))
                review = reviews.get(key)
                rec.set_time(TIMELINE, timestamp=np.datetime64(int(iv["start_ns"]), "ns"))
                confirmed = review is not None and review.verdict == "confirmed"
                level = "WARN" if confirmed else "INFO"
                rec.log(REVIEW_ENTITY, rr.TextLog(review_line(iv, review), level=level))
            rec.flush()
            rec.disconnect()
    except OutputError:
        raise
    except Exception as err:
        raise OutputError(f"{str(out)!r}: cannot write the review recording: {err}") from err
    return out


__all__ = [
    "REVIEW_ENTITY",
    "recording_id",
    "review_line",
    "review_sidecar",
    "write_review_recording",
]
