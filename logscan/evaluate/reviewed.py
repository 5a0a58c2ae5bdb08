"""Ground truth from review verdicts (``logscan eval RUN --reviews``).

A log counts as labelled by its reviewers once every interval the scan flagged in it
has a verdict: the *confirmed* intervals are its anomaly spans, the *accepted* ones
and everything outside the intervals normal. A log with an open interval, or with no
interval at all (nothing to review), has no ground truth from the reviews; the first
is named in one line, so a reviewer knows what is left to do.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from logscan.evaluate.groundtruth import GroundTruth, LogTruth, scenario_from_name

#: ``run.json`` profiles -> ground-truth domains.
_DOMAINS = {"driving": "driving", "manipulation": "manipulation"}


def truth_from_reviews(
    run_dir: Path, meta: Mapping[str, Any], intervals: pd.DataFrame, *, warn: Callable[[str], None]
) -> GroundTruth:
    """The logs of the run whose every interval has a verdict, as ground truth."""
    from logscan.review import load_reviews, with_keys

    reviews = load_reviews(run_dir)
    logs: dict[str, LogTruth] = {}
    if not len(intervals) or not reviews:
        return GroundTruth(logs=logs, source=f"{run_dir / 'reviews.json'}")
    keyed = with_keys(intervals)
    for log, rows in keyed.groupby(keyed["log"].astype(str), sort=True):
        verdicts = [reviews[k].verdict if k in reviews else "open" for k in rows["key"]]
        if all(v == "open" for v in verdicts):
            continue
        n_open = verdicts.count("open")
        if n_open:
            warn(
                f"{log}: {n_open} of {len(verdicts)} interval(s) not reviewed: not used as ground truth"
            )
            continue
        profile = str((meta.get("logs", {}).get(log) or {}).get("profile", ""))
        domain = _DOMAINS.get(profile)
        if domain is None:
            warn(f"{log}: profile {profile!r} unknown: not used as ground truth")
            continue
        spans = tuple(
            sorted(
                (int(r["start_ns"]), int(r["end_ns"]))
                for r, v in zip(rows.to_dict("records"), verdicts, strict=True)
                if v == "confirmed"
            )
        )
        logs[log] = LogTruth(log, domain, scenario_from_name(log), spans)  # type: ignore[arg-type]
    return GroundTruth(logs=logs, source=f"reviews {run_dir / 'reviews.json'}")


def with_reviews(labels: GroundTruth | None, reviewed: GroundTruth) -> GroundTruth:
    """``labels`` for the logs they cover, the reviews' truth for the others."""
    if labels is None or not labels.logs:
        return reviewed
    extra = {k: v for k, v in reviewed.logs.items() if k not in labels.logs}
    if not extra:
        return labels
    return GroundTruth(
        logs={**labels.logs, **extra},
        source=f"{labels.source} + {reviewed.source} ({len(extra)} log(s))",
    )


__all__ = ["truth_from_reviews", "with_reviews"]
