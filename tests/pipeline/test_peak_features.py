"""The peak frames of image-only intervals, read back from their logs for the causes."""

from __future__ import annotations

import shutil
from pathlib import Path

from logfiles import CAM, times_at, write_mcap_ros2

from logscan.causes import cause_input, group_causes
from logscan.config import load_config
from logscan.pipeline import peak_features
from logscan.pipeline.context import ScanContext
from logscan.records import Interval


def test_the_same_scene_in_two_logs_is_one_image_cause(tmp_path: Path) -> None:
    times = times_at(10, 3)
    a = write_mcap_ros2(tmp_path / "a.mcap", times)
    b = tmp_path / "b.mcap"
    shutil.copy(a, b)
    ctx = ScanContext.from_config(load_config(None, {"scan.cache": str(tmp_path / "c.sqlite")}))
    ivs = [
        Interval(k, name, CAM, times[5], times[15], 3, ("scod",), times[10], 2.0, ())
        for k, name in enumerate(("a.mcap", "b.mcap"))
    ]
    missing = Interval(2, "gone.mcap", CAM, times[0], times[4], 2, ("scod",), times[2], 1.5, ())
    feats = peak_features(ctx, {"a.mcap": a, "b.mcap": b}, [*ivs, missing])
    assert set(feats) == {ivs[0].key, ivs[1].key}  # a log it cannot find stays out (single)
    (fa, da), (fb, db) = feats[ivs[0].key], feats[ivs[1].key]
    assert fa.shape == fb.shape and fa.ndim == 1 and da is not None and da >= 0.0 and db == da
    [cause, single] = group_causes([cause_input(iv) for iv in [*ivs, missing]], embed=lambda t: [], image_features=feats)  # fmt: skip
    assert cause.size == 2 and cause.logs == ("a.mcap", "b.mcap") and single.size == 1
