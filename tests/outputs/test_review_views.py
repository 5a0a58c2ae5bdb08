"""The report's review aids as data: the filmstrip of a long log."""

from __future__ import annotations


def test_filmstrip_of_a_long_log_keeps_every_flagged_frame_within_its_budget() -> None:
    import pandas as pd

    from logscan.outputs.review_views import filmstrip

    n = 2 * 3600  # an hour at 2 Hz
    flags = [None if i % 97 == 0 else (i % 500 == 7) for i in range(n)]
    sel = pd.DataFrame({"topic": "/cam", "t_ns": [i * 500_000_000 for i in range(n)],
                        "flag_fused": pd.array(flags, dtype="boolean"),
                        "thumb": [f"t/{i}.jpg" for i in range(n)], "interval_id": None})  # fmt: skip
    [fs] = filmstrip(sel, 0, limit=120)
    assert fs["n"] == n and fs["every_s"] == 30.0
    assert sum(f["state"] == "flagged" for f in fs["frames"]) == sum(f is True for f in flags)
    assert len(fs["frames"]) <= 120 + 30
    assert [f["t_s"] for f in fs["frames"]] == sorted(f["t_s"] for f in fs["frames"])
