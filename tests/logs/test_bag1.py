"""ROS 1 bags without rosbags' AnyReader: the same reading, checked against AnyReader."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from logfiles import CAM, T0, times_at, write_ros1_bag
from rosbags.highlevel import AnyReader

from logscan.errors import LogReadError
from logscan.logs import open_log
from logscan.logs.bag1 import DefinitionMismatch, Ros1Reader

ROOT = Path(__file__).resolve().parents[2]


def _read(reader: AnyReader | Ros1Reader) -> tuple[object, ...]:
    topics = {name: (t.msgtype, t.msgcount) for name, t in reader.topics.items()}
    conns = [(c.topic, c.msgtype, c.digest) for c in reader.connections]
    msgs = [(c.topic, t, data) for c, t, data in reader.messages()]
    window = [t for _, t, _ in reader.messages(reader.connections[:1], T0 + 10**9, T0 + 2 * 10**9)]
    decoded = [
        reader.deserialize(data, c.msgtype).header.stamp.sec  # type: ignore[attr-defined]
        for c, _, data in reader.messages([c for c in reader.connections if c.topic == CAM])
    ]
    return topics, conns, msgs, window, decoded


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_reads_what_anyreader_reads(tmp_path: Path, compression: str | None) -> None:
    bag = write_ros1_bag(tmp_path / "a.bag", times_at(5, 3), compression=compression)
    with AnyReader([bag]) as theirs:
        expected = _read(theirs)
    ours = Ros1Reader([bag])
    ours.open()
    try:
        assert _read(ours) == expected
        assert len(expected[2]) == 16 and len(expected[3]) == 5  # 15 frames and the task
    finally:
        ours.close()


def test_several_bags_read_as_one_in_time_order(tmp_path: Path) -> None:
    a = write_ros1_bag(tmp_path / "a.bag", times_at(4, 2))
    b = write_ros1_bag(tmp_path / "b.bag", times_at(4, 2, start=T0 + 125_000_000))
    with AnyReader([a, b]) as theirs:
        expected = _read(theirs)
    ours = Ros1Reader([a, b])
    ours.open()
    try:
        got = _read(ours)
    finally:
        ours.close()
    assert got == expected
    times = [t for _, t, _ in got[2]]  # type: ignore[index]
    assert times == sorted(times) and got[0][CAM] == (expected[0][CAM][0], 16)  # type: ignore[index]


def test_a_definition_that_does_not_match_its_md5_is_one_line(tmp_path: Path) -> None:
    bag = write_ros1_bag(tmp_path / "a.bag", times_at(5, 1))
    data = bag.read_bytes()
    start = data.index(b"md5sum=") + len(b"md5sum=")
    digest = data[start : start + 32]
    bag.write_bytes(data.replace(b"md5sum=" + digest, b"md5sum=" + b"0" * 32))
    ours = Ros1Reader([bag])
    with pytest.raises(DefinitionMismatch, match="hash mismatch"):
        ours.open()
    with pytest.raises(LogReadError) as err:
        open_log(bag).__enter__()
    assert "a.bag" in str(err.value) and "hash mismatch" in str(err.value)
    assert "\n" not in str(err.value)


def test_reading_a_ros1_bag_imports_no_ros2_storage(tmp_path: Path) -> None:
    bag = write_ros1_bag(tmp_path / "a.bag", times_at(5, 2))
    code = (
        "import json, sys\n"
        "from logscan.logs import open_log, sample_frames\n"
        f"with open_log({str(bag)!r}) as log:\n"
        f"    n = len(list(sample_frames(log, {CAM!r}, 2.0)))\n"
        "print(json.dumps([n, sorted(sys.modules)]))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    n, mods = json.loads(out.stdout)
    assert n == 5  # the bag was read (2 Hz over 1.8 s, nearest frames)
    for name in ("rosbags.highlevel", "rosbags.rosbag2", "ruamel.yaml", "apsw"):
        assert name not in mods, name
    assert "rosbags.rosbag1" in mods  # the probe sees what was imported
