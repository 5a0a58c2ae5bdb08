"""The report's score timeline: unobserved frames are grey, never drawn as judged."""

from __future__ import annotations

import numpy as np
import pandas as pd

from logscan.outputs.timeline import GREY, fused_states, timeline_svg, unobserved_mask

S = 1_000_000_000


def _frames() -> pd.DataFrame:
    n = 8
    states = ["described"] * 3 + ["unmatched"] * 3 + ["described", "no_source"]
    emb = [0.1, 0.2, 3.0, np.nan, np.nan, np.nan, 0.1, np.nan]
    fused = [False, False, True, None, None, None, False, True]
    return pd.DataFrame(
        {
            "t_ns": [i * S // 2 for i in range(n)],
            "description_state": states,
            "score_embedding": emb,
            "threshold_embedding": [1.0] * n,
            "flag_embedding": pd.array([e > 1.0 if e == e else None for e in emb], "boolean"),
            "flag_fused": pd.array(fused, dtype="boolean"),
        }
    )


def test_masks_read_states_and_the_nullable_fused_flag() -> None:
    f = _frames()
    assert unobserved_mask(f).tolist() == [False] * 3 + [True] * 3 + [False, True]
    flagged, unseen = fused_states(f)
    assert flagged.tolist() == [False, False, True, False, False, False, False, True]
    assert unseen.tolist() == [False] * 3 + [True] * 3 + [False, False]


def test_timeline_shades_unobserved_frames_and_breaks_the_score_line() -> None:
    svg = timeline_svg(_frames(), pd.DataFrame(), ["embedding"], start_ns=0)
    assert svg.count("no perception described") == 2  # two runs: frames 3-5 and 7
    assert svg.count(f'fill="{GREY}"><title>unobserved</title>') == 3  # the fused row
    assert svg.count('fill="#c62828"/>') >= 2  # flagged fused frames (and a flagged score)
    assert svg.count("<polyline") == 1  # frames 0-2; frame 6 alone is a dot, not a bridge
