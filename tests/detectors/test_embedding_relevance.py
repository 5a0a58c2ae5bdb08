"""Relevance weighting end to end: the relations stage places objects, the embedding detector
weighs their novelty by it, and the scan's tables say so (logs of ``tools/evalgen --corpus dev``,
written by the real MCAP writer, perception in label-only vision_msgs and JSON)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "evalgen"))

from logscan_evalgen.dev import dev_drives  # noqa: E402
from logscan_evalgen.generate import write_drive  # noqa: E402
from logscan_evalgen.world import drives  # noqa: E402

import logscan  # noqa: E402
from logscan.detectors.embedding_relevance import ordinary_classes  # noqa: E402

SCANNED = ("dev/drive/stop_sign_on_billboard", "dev/drive/tyre_on_road")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, logscan.Run]:
    tmp = tmp_path_factory.mktemp("relevance")
    for i, d in enumerate(x for x in drives() if x.split == "fit"):
        write_drive(d, tmp / "nominal", i)
    wanted = [d for d in dev_drives() if d.name in SCANNED]
    for i, d in enumerate(wanted):
        write_drive(d, tmp / "logs", 10 + i)
    out = {}
    for weight in (0.3, 1.0):
        out[str(weight)] = logscan.scan(
            tmp / "logs" / "dev",
            config={
                "describe.describer": "relations",
                "scan.detectors": ["embedding"],
                "scan.nominal": str(tmp / "nominal" / "fit"),
                "scan.cache": str(tmp / f"cache-{weight}" / "c.sqlite"),
                "detect.embedding.off_lane_weight": weight,
                "scan.recordings": False,
                "scan.thumbnails": False,
                "scan.report": False,
            },
            out=tmp / f"run-{weight}",
        )
    return out


def _reasons(frames) -> list[str]:  # type: ignore[no-untyped-def]
    return [r["text"] for v in frames["reasons"].dropna() for r in json.loads(v)]


def test_scan_weighs_roadside_novelty_and_keeps_lane_and_sign_anomalies(
    runs: dict[str, logscan.Run],
) -> None:
    weighed, flat = runs["0.3"].frames, runs["1.0"].frames
    # the same frames, scored twice: beside the road the weighted scores are lower
    assert len(weighed) == len(flat) > 0
    lower = weighed["score_embedding"] < flat["score_embedding"] - 1e-9
    assert lower.any() and not (weighed["score_embedding"] > flat["score_embedding"] + 1e-9).any()
    assert any("off the ego lane" in t for t in _reasons(weighed))
    assert not any("off the ego lane" in t for t in _reasons(flat))
    # both anomalies are still flagged: the tyre in the ego lane, and the stop sign on a
    # billboard beside the road, which keeps its weight because it looks like a sign
    for log in ("drive/stop_sign_on_billboard.mcap", "drive/tyre_on_road.mcap"):
        assert (runs["0.3"].intervals["log"] == log).any(), log
    sign = weighed[weighed["log"] == "drive/stop_sign_on_billboard.mcap"]
    assert any("stop sign" in t for t in _reasons(sign[sign["flag_fused"].fillna(False)]))


def test_ordinary_classes_leave_out_the_reactive_ones_whatever_their_case() -> None:
    assert ordinary_classes(["Stop Sign", "bench", "traffic cone"], ["stop sign"]) == [
        "bench",
        "traffic cone",
    ]
