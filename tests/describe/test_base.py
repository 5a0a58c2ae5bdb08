"""The describe context: perception streamed from the open log, small topics kept."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import perception_logs as pl
import pytest

from logscan.describe import AnnotationsDescriber, context_for, load_context
from logscan.describe.base import LogMessages
from logscan.logs import open_log, sample_frames
from logscan.logs.typestore import ros1_typestore, ros2_typestore

FRONT = "/camera/front/image_raw/compressed"
DETS = "/perception/detections"
TASK = "/robot/task"
BOX = (40.0, 30.0, 10.0, 8.0)


def _drive(tmp_path: Path, *, garbage_every: int = 0) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times(seconds=5.0)
    msgs = pl.camera(ts, FRONT, times)
    for i, t in enumerate(times):
        arr: Any = pl.detections(ts, t, "cam", [("car", 0.9, "", BOX)])
        if garbage_every and i % garbage_every == 3:
            arr = b"\x00\x01garbage"  # a truncated CDR payload
        msgs.append((DETS, "vision_msgs/msg/Detection2DArray", t + 5_000_000, arr))
    msgs.append(pl.string(ts, TASK, times[0], "pick up the red block"))
    return pl.write_mcap_cdr(tmp_path / "d.mcap", ts, msgs)


class _Spy:
    """An open log whose ``raw_messages`` calls are recorded (topics asked for)."""

    def __init__(self, log: Any) -> None:
        self.log, self.reads = log, []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.log, name)

    def raw_messages(self, topics: Any = None, *a: Any, **kw: Any) -> Any:
        self.reads.append(tuple(topics or ()))
        return self.log.raw_messages(topics, *a, **kw)


def test_perception_is_read_from_the_log_at_each_use_and_never_kept(tmp_path: Path) -> None:
    with open_log(_drive(tmp_path)) as lg:
        spy = _Spy(lg)
        ctx = load_context(spy, lg.info)
        assert isinstance(ctx.messages, LogMessages)
        assert set(ctx.messages) == {DETS, TASK}
        assert spy.reads == [(TASK,)]  # the small topic is read now ...
        assert isinstance(ctx.messages[TASK], list) and len(ctx.messages[TASK]) == 1
        first = [m.log_time_ns for m in ctx.messages[DETS]]
        second = [m.log_time_ns for m in ctx.messages[DETS]]
        assert len(first) == 50 and first == second
        assert spy.reads == [(TASK,), (DETS,), (DETS,)]  # ... perception at each iteration
        assert ctx.messages.get("/not/there") is None
        with pytest.raises(KeyError):
            ctx.messages["/not/there"]


def test_undecodable_messages_are_counted_once_however_often_a_topic_is_read(
    tmp_path: Path,
) -> None:
    with open_log(_drive(tmp_path, garbage_every=10)) as lg:
        ctx = load_context(lg)
        assert ctx.undecodable == {}  # nothing read yet
        for _ in range(3):
            assert sum(1 for _ in ctx.messages[DETS]) == 45
        n, first = ctx.undecodable[DETS]
        assert n == 5 and first


def test_describing_a_ros1_bag_while_its_frames_are_sampled(tmp_path: Path) -> None:
    """The perception topic is read while the frame generator is suspended (the bag reader's
    chunk state is shared): frames and descriptions come out as from separate passes."""
    ts = ros1_typestore()
    vts = pl.ros1_vision_typestore()
    times = pl.camera_times(seconds=5.0)
    msgs = pl.camera(ts, FRONT, times, ros1=True)
    for t in times:
        arr = pl.detections_ros1(vts, t, "cam", [(3, 0.9, BOX)])
        msgs.append((DETS, "vision_msgs/msg/Detection2DArray", t + 5_000_000, arr))
    path = pl.write_ros1_bag(tmp_path / "d.bag", vts, msgs)
    describer = AnnotationsDescriber()
    with open_log(path) as lg:
        alone = [(f.t_ns, f.digest) for f in sample_frames(lg, FRONT, rate_hz=2.0)]
    with open_log(path) as lg:
        ctx = context_for(lg, describer)
        got, states = [], []
        for frame in sample_frames(lg, FRONT, rate_hz=2.0):  # describe inside the iteration
            got.append((frame.t_ns, frame.digest))
            states.extend(d.state for d in describer.describe([frame], ctx))
    assert got == alone and len(got) >= 10
    assert states == ["described"] * len(got)


def test_field_of_reads_objects_mappings_and_dotted_names_alike() -> None:
    from types import MappingProxyType, SimpleNamespace

    from logscan.describe.base import field_of

    msg = SimpleNamespace(header=SimpleNamespace(frame_id="cam", stamp=None), score=0.0)
    assert field_of(msg, "header.frame_id") == "cam"
    assert field_of(msg, "header.stamp", "header.frame_id") == "cam"  # None: the next name
    assert field_of(msg, "score") == 0.0  # a falsy value is present
    assert field_of(msg, "header.stamp.sec", default=-1) == -1  # walks through None: absent
    doc = {"items": [1], "header": MappingProxyType({"frame_id": "lidar"})}
    assert field_of(doc, "items") == [1]  # a key, never the mapping's method of that name
    assert field_of(doc, "header.frame_id") == "lidar"  # any Mapping, not only dict
    assert field_of(doc, "keys", default="none") == "none"
    assert field_of(None, "header", default=3) == 3
    for _ in range(2):  # the per-type and per-name memos give the same answers again
        assert field_of([msg, doc][_], "header.frame_id") == ["cam", "lidar"][_]
