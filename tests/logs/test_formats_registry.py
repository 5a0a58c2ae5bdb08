"""The FORMATS contract, run over every registry entry.

Each entry must open a tiny log written by the real writer (mcap, rosbags) and
yield the same frames: the same topic roles, the same 2 Hz sample times, the
same pixels, the same stamps, whatever the container. A new entry without a
writer here fails ``test_every_format_has_a_writer``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from logfiles import CAM, T0, TASK, H, W, level, make_log, times_at

from logscan.errors import LogReadError
from logscan.logs import FORMATS, LogReader, SampleStats, open_log, sample_frames
from logscan.logs.formats import format_key
from logscan.registry import Registry

#: Per FORMATS key, the writer kinds (tests/logs/logfiles.py) whose files it opens.
WRITERS = {
    ".mcap": ("mcap-ros2", "mcap-ros1", "mcap-protobuf", "mcap-json"),
    ".bag": ("ros1-bag", "ros1-bag-lz4"),
    ".db3": ("ros2-db3",),
    "dir": ("ros2-bag", "ros2-bag-mcap"),
}
CASES = [(key, kind) for key in WRITERS for kind in WRITERS[key]]
TIMES = times_at(10, 2)  # 20 frames over 2 s: the 2 Hz grid picks every 5th
#: The 2 Hz sample of TIMES (the last slot takes the last frame, 100 ms early).
SAMPLED = [0, 5, 10, 15, 19]


def test_formats_is_a_registry_and_every_format_has_a_writer() -> None:
    assert isinstance(FORMATS, Registry)
    assert set(FORMATS) == set(WRITERS), "a format without a contract writer here"


@pytest.mark.parametrize(("key", "kind"), CASES, ids=[f"{k}:{w}" for k, w in CASES])
def test_every_format_opens_a_real_file_and_yields_the_frames_contract(
    key: str, kind: str, tmp_path: Path
) -> None:
    path = make_log(kind, tmp_path, TIMES)
    assert format_key(path) == key  # the file lands on this registry entry
    with open_log(path) as log:
        assert isinstance(log, LogReader)
        roles = {t.name: t.role for t in log.info.topics}
        assert roles == {CAM: "camera", TASK: "task"}
        stats = SampleStats()
        frames = list(sample_frames(log, CAM, rate_hz=2.0, stats=stats))
    assert [f.t_ns for f in frames] == [TIMES[i] for i in SAMPLED]
    assert all(f.topic == CAM for f in frames)
    assert all(f.t_ns - T0 == i * 100_000_000 for f, i in zip(frames, SAMPLED, strict=True))
    for f, i in zip(frames, SAMPLED, strict=True):
        assert f.image.shape == (H, W, 3) and f.image.dtype == np.uint8
        assert abs(int(np.median(f.image)) - level(i)) <= 2  # JPEG: near, not equal
        assert len(f.digest) == 64
    assert len({f.digest for f in frames}) == len(frames)
    assert stats.corrupt == [] and stats.sampled == len(SAMPLED)


def test_all_formats_yield_the_same_frames(tmp_path: Path) -> None:
    """The container does not change what is sampled: times and pixels agree across entries."""
    seen: dict[str, tuple[list[int], list[int]]] = {}
    for key, kind in CASES:
        folder = tmp_path / kind
        folder.mkdir()
        with open_log(make_log(kind, folder, TIMES)) as log:
            frames = list(sample_frames(log, CAM, rate_hz=2.0))
        seen[f"{key}:{kind}"] = (
            [f.t_ns for f in frames],
            [int(np.median(f.image)) for f in frames],
        )
    first = next(iter(seen.values()))
    assert all(v == first for v in seen.values()), seen


def test_a_registered_format_is_used_and_an_unknown_one_is_a_one_line_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = make_log("mcap-ros2", tmp_path, TIMES)
    alias = src.rename(tmp_path / "log.rec")
    with pytest.raises(LogReadError, match=r"log.rec.*unknown log format \(suffix '.rec'"):
        open_log(alias)
    # a plugin adds a format with one line (here: a lazy "module:attr" entry)
    monkeypatch.setitem(FORMATS, ".rec", "logscan.logs.mcap_reader:McapLog")
    with open_log(alias) as log:
        assert len(list(sample_frames(log, CAM))) == len(SAMPLED)
    from logscan.logs import find_logs

    assert find_logs(tmp_path) == [alias]
