"""Builders of small results frames for the evaluation tests (not a test module)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

S = 1_000_000_000  # one second in ns
STEP = S // 2  # 2 Hz sampling


def steps(
    log: str,
    times: ArrayLike,
    flags: Mapping[str, ArrayLike],
    scores: Mapping[str, ArrayLike] | None = None,
    thresholds: Mapping[str, float] | None = None,
) -> pd.DataFrame:
    """Rows of one log with the results.parquet columns for the given detectors."""
    t = np.asarray(times, dtype=np.int64)
    n = len(t)
    cols: dict[str, object] = {
        "log": [log] * n,
        "topic": ["/camera/front/image/compressed"] * n,
        "t_ns": t,
    }
    for d, f in flags.items():
        if d != "fused":
            sc = (scores or {}).get(d, f)
            cols[f"score_{d}"] = np.asarray(sc, dtype=float)
            cols[f"threshold_{d}"] = np.full(n, (thresholds or {}).get(d, 0.5))
        cols[f"flag_{d}"] = pd.array(np.asarray(f, dtype=bool), dtype="boolean")
    cols["interval_id"] = pd.array([None] * n, dtype="Int64")
    return pd.DataFrame(cols)


def concat(*frames: pd.DataFrame) -> pd.DataFrame:
    return pd.concat(frames, ignore_index=True)
