"""A scan over video cameras (issue 32): damaged streams are counted, one line per log and
camera, and the rest of the batch is scanned; the recording carries the video."""

from __future__ import annotations

import pytest
from videofiles import encode, write_video_log

import logscan

T0 = 1_700_000_000_000_000_000


def _times(n: int) -> list[int]:
    return [T0 + round(k * 1e9 / 30) for k in range(n)]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> logscan.Run:
    tmp = tmp_path_factory.mktemp("video")
    stream = encode(120, gop=20)
    root = tmp / "logs"
    for name in ("cut", "drop", "corrupt", "good"):
        pk, times = list(stream), _times(len(stream))
        if name == "cut":  # recorded from mid-GOP: no keyframe before frame 20
            pk, times = pk[7:], times[7:]
        elif name == "drop":  # a reference frame lost
            del pk[23], times[23]
        elif name == "corrupt":  # slice data scrambled
            data = bytearray(pk[23][0])
            for j in range(6, len(data)):
                data[j] ^= 0x5A
            pk[23] = (bytes(data), False)
        (root / name).mkdir(parents=True)
        write_video_log("fox-ros2-mcap", root / name, pk, times)
    cfg = tmp / "logscan.toml"
    cfg.write_text(
        f'[scan]\ndetectors = []\ncache = "{tmp / "cache.sqlite"}"\nthumbnails = true\n'
        '[llm]\nbackend = "none"\n'
    )
    return logscan.scan(root, cfg, out=tmp / "run")


def test_damaged_video_logs_are_counted_and_the_batch_is_scanned(run: logscan.Run) -> None:
    s = run.summary
    assert s["logs_failed"] == 0, s["errors"]
    logs = run.meta["logs"]
    assert {n: logs[n]["corrupt_frames"] for n in logs} == {
        "cut/v.mcap": 1, "drop/v.mcap": 1, "corrupt/v.mcap": 1, "good/v.mcap": 0,
    }  # fmt: skip
    assert s["corrupt_frames"] == 3
    lines = [w for w in s["warnings"] if "could not be decoded" in w]
    assert len(lines) == 3 and all("\n" not in w for w in lines)
    assert any("no keyframe yet" in w and w.startswith("cut/v.mcap:") for w in lines)
    assert any("reference frame(s) lost" in w and w.startswith("drop/v.mcap:") for w in lines)
    frames = run.frames
    sampled = {str(k): int(v) for k, v in frames.groupby("log").size().items()}
    assert sampled == {"cut/v.mcap": 7, "drop/v.mcap": 8, "corrupt/v.mcap": 8, "good/v.mcap": 9}


def test_video_logs_get_recordings_with_the_stream(run: logscan.Run) -> None:
    recs = sorted((run.dir / "recordings").glob("*.rrd"))
    assert len(recs) == 4
    assert not [n for n in run.summary["notes"] if "rerun cannot carry" in n]
