"""Tiny real logs for the logs-layer tests, written with the real writers.

The ROS messages and the ROS 2 MCAP / ROS 1 bag / ROS 2 bag writers are the sample
generator's (:mod:`logscan_samplegen.writers`, :mod:`logscan_samplegen.rosio`); the other
makers use a different writer library each on purpose (``mcap_ros2``, ``mcap_ros1``,
``mcap_protobuf``, JSON), so the readers meet every writer a robot stack uses.

Every maker writes a camera topic (JPEG ``CompressedImage`` unless told
otherwise) at the given log times, plus a ``/task`` text topic, and returns the
log's path. Frame ``i`` is a flat image of grey level ``level(i)``, so a test
can tell from the decoded pixels which message was chosen.
"""

from __future__ import annotations

import base64
import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs.typestore import ros1_typestore, ros2_typestore
from logscan_samplegen.rosio import write_bag1, write_bag2, write_ros_mcap
from logscan_samplegen.writers import ROS_TYPES, Rec, ros_message

T0 = 1_700_000_000_000_000_000
CAM = "/camera/front/image/compressed"
RAW_CAM = "/camera/front/image_raw"
TASK = "/task"
W, H = 32, 24

MCAP_KINDS = ("mcap-ros2", "mcap-ros1", "mcap-protobuf", "mcap-json")
BAG_KINDS = ("ros1-bag", "ros1-bag-bz2", "ros1-bag-lz4", "ros2-bag", "ros2-bag-mcap", "ros2-db3")
ALL_KINDS = MCAP_KINDS + BAG_KINDS


def level(i: int) -> int:
    """Grey level of frame ``i``: distinct for the first 25 frames, then cycling."""
    return (i * 10) % 250


def rgb(i: int) -> np.ndarray:
    return np.full((H, W, 3), level(i), dtype=np.uint8)


def jpeg(i: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", rgb(i), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


def times_at(rate_hz: float, seconds: float, start: int = T0) -> list[int]:
    n = round(rate_hz * seconds)
    return [start + round(k * 1e9 / rate_hz) for k in range(n)]


def _camera_msgs(times: Sequence[int], raw: bool, *, ros1: bool) -> list[tuple[str, str, int, Any]]:
    """(topic, type, t, rosbags message) from the ROS 1 or ROS 2 typestore.

    The messages are built by the sample generator's :func:`ros_message` (one message
    layout for every ROS log in the repository); only the ROS 1 header has a sequence.
    """
    ts = ros1_typestore() if ros1 else ros2_typestore()
    out: list[tuple[str, str, int, Any]] = []
    for i, t in enumerate(times):
        if raw:
            rec = Rec(RAW_CAM, "raw", t, rgb(i), stamp_ns=t, frame_id="cam")
        else:
            rec = Rec(CAM, "jpeg", t, jpeg(i), stamp_ns=t, frame_id="cam")
        out.append((rec.topic, ROS_TYPES[rec.kind], t, ros_message(ts, rec, i)))
    task = Rec(TASK, "text", times[0] if times else T0, "put the purple blocks in a green bowl")
    out.append((TASK, ROS_TYPES["text"], task.t_ns, ros_message(ts, task, 0)))
    return sorted(out, key=lambda x: x[2])


def _ros2_msgs(times: Sequence[int], raw: bool) -> list[tuple[str, str, int, Any]]:
    return _camera_msgs(times, raw, ros1=False)


def _ros1_msgs(times: Sequence[int], raw: bool) -> list[tuple[str, str, int, Any]]:
    return _camera_msgs(times, raw, ros1=True)


def write_mcap_cdr(
    path: Path,
    times: Sequence[int],
    *,
    raw: bool = False,
    compression: CompressionType = CompressionType.NONE,
    chunk_size: int = 4096,
    **writer_kw: Any,
) -> Path:
    """ROS 2 MCAP through mcap's low-level writer (so every option can be varied)."""
    return write_ros_mcap(
        path,
        ros2_typestore(),
        _ros2_msgs(times, raw),
        chunk_size=chunk_size,
        compression=compression,
        library="logscan-tests",
        **writer_kw,
    )


def write_mcap_ros2(path: Path, times: Sequence[int], raw: bool = False) -> Path:
    """ROS 2 MCAP through ``mcap_ros2.writer`` (zstd chunks, its defaults)."""
    from mcap_ros2.writer import Writer

    ts = ros2_typestore()
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        schemas: dict[str, Any] = {}
        for topic, typ, t, msg in _ros2_msgs(times, raw):
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
            w.write_message(topic, schemas[typ], _as_dict(msg), log_time=t, publish_time=t)
        w.finish()
    return path


def _as_dict(msg: Any) -> Any:
    if hasattr(msg, "__dataclass_fields__"):
        return {
            k: _as_dict(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"
        }
    if isinstance(msg, np.ndarray):
        return msg.tobytes() if msg.dtype == np.uint8 else msg.tolist()
    return msg


def write_mcap_ros1(path: Path, times: Sequence[int], raw: bool = False) -> Path:
    """ROS 1 MCAP through ``mcap_ros1.writer`` with genpy classes from the definitions."""
    from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
    from mcap_ros1.writer import Writer

    ts = ros1_typestore()
    classes: dict[str, Any] = {}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        for topic, typ, t, msg in _ros1_msgs(times, raw):
            name = typ.replace("/msg/", "/")
            if name not in classes:
                classes[name] = generate_dynamic(name, ts.generate_msgdef(typ)[0])[name]
            cls = classes[name]
            if typ.endswith("String"):
                obj = cls(data=msg.data)
            else:
                hdr = cls._slot_types  # noqa: F841 - genpy builds nested defaults
                obj = cls()
                obj.header.seq = msg.header.seq
                obj.header.stamp.secs = msg.header.stamp.sec
                obj.header.stamp.nsecs = msg.header.stamp.nanosec
                obj.header.frame_id = "cam"
                if raw:
                    obj.height, obj.width, obj.encoding, obj.step = H, W, "rgb8", W * 3
                    obj.data = msg.data.tobytes()
                else:
                    obj.format, obj.data = "jpeg", msg.data.tobytes()
            w.write_message(topic, obj, log_time=t, publish_time=t)
        w.finish()
    return path


def write_mcap_protobuf(path: Path, times: Sequence[int], raw: bool = False) -> Path:
    """foxglove protobuf MCAP through ``mcap_protobuf.writer``."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap_protobuf.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        for i, t in enumerate(times):
            if raw:
                m: Any = RawImage(
                    width=W, height=H, encoding="rgb8", step=W * 3, data=rgb(i).tobytes()
                )
                m.timestamp.FromNanoseconds(t)
                w.write_message(RAW_CAM, m, log_time=t, publish_time=t)
            else:
                m = CompressedImage(format="jpeg", data=jpeg(i), frame_id="cam")
                m.timestamp.FromNanoseconds(t)
                w.write_message(CAM, m, log_time=t, publish_time=t)
            if i == 0:
                w.write_message(
                    TASK, Log(message="a task", name="task"), log_time=t, publish_time=t
                )
        w.finish()
    return path


def write_mcap_json(path: Path, times: Sequence[int], raw: bool = False) -> Path:
    """foxglove JSON MCAP (base64 image data) through mcap's writer."""
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=4096, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        name = "foxglove.RawImage" if raw else "foxglove.CompressedImage"
        sid = w.register_schema(name, "jsonschema", b'{"type": "object"}')
        tid = w.register_schema("Task", "jsonschema", b'{"type": "object"}')
        cam = w.register_channel(RAW_CAM if raw else CAM, "json", sid)
        task = w.register_channel(TASK, "json", tid)
        for i, t in enumerate(times):
            stamp = {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}
            if raw:
                body: dict[str, Any] = {
                    "timestamp": stamp,
                    "width": W,
                    "height": H,
                    "encoding": "rgb8",
                    "step": W * 3,
                    "data": base64.b64encode(rgb(i).tobytes()).decode(),
                }
            else:
                body = {
                    "timestamp": stamp,
                    "frame_id": "cam",
                    "format": "jpeg",
                    "data": base64.b64encode(jpeg(i)).decode(),
                }
            w.add_message(cam, t, json.dumps(body).encode(), t)
            if i == 0:
                w.add_message(task, t, json.dumps({"data": "a task"}).encode(), t)
        w.finish()
    return path


def write_ros1_bag(
    path: Path,
    times: Sequence[int],
    raw: bool = False,
    compression: str | None = None,
    chunk_threshold: int | None = None,
) -> Path:
    """ROS 1 bag through ``rosbags.rosbag1.Writer``; messages written in the given order."""
    msgs = _ros1_msgs(times, raw)
    if sorted(times) != list(times):
        msgs = _in_given_order(msgs, times)
    return write_bag1(
        path, ros1_typestore(), msgs, compression=compression, chunk_threshold=chunk_threshold
    )


def _in_given_order(
    msgs: list[tuple[str, str, int, Any]], times: Sequence[int]
) -> list[tuple[str, str, int, Any]]:
    pos = {t: k for k, t in enumerate(times)}
    return sorted(msgs, key=lambda m: pos.get(m[2], -1) if m[0] != TASK else -1)


def write_ros2_bag(
    path: Path, times: Sequence[int], raw: bool = False, storage: str = "sqlite3"
) -> Path:
    """ROS 2 bag folder through ``rosbags.rosbag2.Writer`` (sqlite3 or mcap storage)."""
    return write_bag2(path, ros2_typestore(), _ros2_msgs(times, raw), storage=storage)


def write_db3(path: Path, times: Sequence[int], raw: bool = False) -> Path:
    """A bare ``.db3``: the storage file of a ROS 2 bag, taken out of its folder."""
    folder = write_ros2_bag(path.with_suffix(".bagdir"), times, raw)
    db = next(folder.glob("*.db3"))
    shutil.move(str(db), path)
    shutil.rmtree(folder)
    return path


def make_log(kind: str, directory: Path, times: Sequence[int], raw: bool = False) -> Path:
    """Write a log of ``kind`` (see ``ALL_KINDS``) into ``directory``."""
    makers: dict[str, Callable[[], Path]] = {
        "mcap-ros2": lambda: write_mcap_ros2(directory / "log.mcap", times, raw),
        "mcap-ros1": lambda: write_mcap_ros1(directory / "log.mcap", times, raw),
        "mcap-protobuf": lambda: write_mcap_protobuf(directory / "log.mcap", times, raw),
        "mcap-json": lambda: write_mcap_json(directory / "log.mcap", times, raw),
        "ros1-bag": lambda: write_ros1_bag(directory / "log.bag", times, raw),
        "ros1-bag-bz2": lambda: write_ros1_bag(directory / "log.bag", times, raw, "bz2", 4096),
        "ros1-bag-lz4": lambda: write_ros1_bag(directory / "log.bag", times, raw, "lz4", 4096),
        "ros2-bag": lambda: write_ros2_bag(directory / "bag", times, raw),
        "ros2-bag-mcap": lambda: write_ros2_bag(directory / "bag", times, raw, "mcap"),
        "ros2-db3": lambda: write_db3(directory / "log.db3", times, raw),
    }
    return makers[kind]()


#: The ``LogInfo.format`` each kind must report.
EXPECTED_FORMAT = {
    "mcap-ros2": "mcap-ros2",
    "mcap-ros1": "mcap-ros1",
    "mcap-protobuf": "mcap-protobuf",
    "mcap-json": "mcap-json",
    "ros1-bag": "ros1-bag",
    "ros1-bag-bz2": "ros1-bag",
    "ros1-bag-lz4": "ros1-bag",
    "ros2-bag": "ros2-bag",
    "ros2-bag-mcap": "ros2-bag",
    "ros2-db3": "ros2-db3",
}


def write_example_mcap(
    path: Path, encoding: str = "json", n: int = 10, span_ns: int = 90_000_000, **opts: Any
) -> Path:
    """Two channels of schema ``Example`` and one of ``Other``; channels repeated in the
    summary, schemas not (``repeat_schemas=False``)."""
    with open(path, "wb") as fh:
        w = McapWriter(fh, repeat_channels=True, repeat_schemas=False, chunk_size=256, **opts)
        w.start(profile="", library="conformance-like")
        example = w.register_schema("Example", "jsonschema", b"{}")
        other = w.register_schema("Other", "jsonschema", b"{}")
        chans = [w.register_channel(t, encoding, s) for t, s in
                 (("/a", example), ("/b", example), ("/c", other))]  # fmt: skip
        for i in range(n):
            t = T0 + i * span_ns // max(n - 1, 1)
            for k, cid in enumerate(chans):
                if k < 2 or i % 2 == 0:
                    w.add_message(cid, log_time=t, data=b'{"x": 1}', publish_time=t)
        w.finish()
    return path
