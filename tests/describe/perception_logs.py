"""Small real logs with the perception conventions of real stacks (not logscan's samples).

Every writer takes a list of ``(topic, msgtype, log_time_ns, message)`` built
from a rosbags type store (or protobuf / JSON for the foxglove writers) and
writes it with the real writer of that format: ``mcap.Writer`` + CDR (ROS 2
MCAP), ``rosbags.rosbag1.Writer`` (ROS 1 bag), ``rosbags.rosbag2.Writer`` (ROS 2
bag folder), ``mcap_protobuf`` (foxglove protobuf) and ``mcap.Writer`` with JSON
channels.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from logscan_samplegen.rosio import write_bag1, write_bag2, write_ros_mcap

SEC = 1_000_000_000
T0 = 1_700_000_000 * SEC


def jpeg(i: int) -> bytes:
    """A tiny JPEG whose grey level tells frame ``i`` apart."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.full((24, 32, 3), (i * 10) % 250, np.uint8))
    assert ok
    return buf.tobytes()


Msg = tuple[str, str, int, Any]

#: vision_msgs as ROS 1 (noetic, 0.x) recorded it: numeric class ids, Pose2D centre.
VISION_MSGS_ROS1 = {
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/BoundingBox2D": "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nsensor_msgs/Image source_img\n"
    ),
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}


def ros1_vision_typestore() -> Typestore:
    """ROS 1 Noetic types plus the ROS 1 layout of vision_msgs."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    types: dict[str, Any] = {}
    for name, text in VISION_MSGS_ROS1.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def camera_times(rate_hz: float = 10.0, seconds: float = 10.0, start: int = T0) -> list[int]:
    return [start + round(k * SEC / rate_hz) for k in range(round(rate_hz * seconds))]


def lags(n: int, lo_ms: float, hi_ms: float, seed: int = 0) -> list[int]:
    rng = np.random.default_rng(seed)
    return [int(x * 1e6) for x in rng.uniform(lo_ms, hi_ms, n)]


def _time(ts: Typestore, t: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=t % SEC)


def header(ts: Typestore, t: int, frame_id: str, ros1: bool = False) -> Any:
    extra = {"seq": 0} if ros1 else {}
    return ts.types["std_msgs/msg/Header"](**extra, stamp=_time(ts, t), frame_id=frame_id)


def camera(
    ts: Typestore, topic: str, times: Sequence[int], frame_id: str = "cam", ros1: bool = False
) -> list[Msg]:
    """JPEG ``CompressedImage`` frames whose header stamp is their log time."""
    out = []
    for i, t in enumerate(times):
        img = ts.types["sensor_msgs/msg/CompressedImage"](
            header=header(ts, t, frame_id, ros1),
            format="jpeg",
            data=np.frombuffer(jpeg(i), dtype=np.uint8),
        )
        out.append((topic, "sensor_msgs/msg/CompressedImage", t, img))
    return out


def string(ts: Typestore, topic: str, t: int, payload: Any) -> Msg:
    text = payload if isinstance(payload, str) else json.dumps(payload)
    return (topic, "std_msgs/msg/String", t, ts.types["std_msgs/msg/String"](data=text))


def _pose(ts: Typestore) -> Any:
    T = ts.types
    return T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )


def detections(
    ts: Typestore,
    stamp: int,
    frame_id: str,
    dets: Sequence[tuple[str, float, str, tuple[float, float, float, float]]],
    *,
    array_stamp: bool = True,
) -> Any:
    """ROS 2 ``Detection2DArray``: (class_id, score, track id, (cx, cy, w, h)) per detection."""
    T = ts.types
    out = []
    for class_id, score, track, (cx, cy, w, h) in dets:
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=class_id, score=score),
            pose=_pose(ts),
        )
        bbox = T["vision_msgs/msg/BoundingBox2D"](
            center=T["vision_msgs/msg/Pose2D"](
                position=T["vision_msgs/msg/Point2D"](x=cx, y=cy), theta=0.0
            ),
            size_x=w,
            size_y=h,
        )
        out.append(
            T["vision_msgs/msg/Detection2D"](
                header=header(ts, stamp, frame_id), results=[hyp], bbox=bbox, id=track
            )
        )
    hdr = header(ts, stamp if array_stamp else 0, frame_id if array_stamp else "")
    return T["vision_msgs/msg/Detection2DArray"](header=hdr, detections=out)


def detections_ros1(
    ts: Typestore,
    stamp: int,
    frame_id: str,
    dets: Sequence[tuple[int, float, tuple[float, float, float, float]]],
) -> Any:
    """ROS 1 ``Detection2DArray``: (int64 class id, score, (cx, cy, w, h)) per detection."""
    T = ts.types
    empty = T["sensor_msgs/msg/Image"](
        header=header(ts, stamp, frame_id, True),
        height=0,
        width=0,
        encoding="",
        is_bigendian=0,
        step=0,
        data=np.zeros(0, np.uint8),
    )
    out = []
    for class_id, score, (cx, cy, w, h) in dets:
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            id=class_id, score=score, pose=_pose(ts)
        )
        bbox = T["vision_msgs/msg/BoundingBox2D"](
            center=T["geometry_msgs/msg/Pose2D"](x=cx, y=cy, theta=0.0), size_x=w, size_y=h
        )
        out.append(
            T["vision_msgs/msg/Detection2D"](
                header=header(ts, stamp, frame_id, True), results=[hyp], bbox=bbox, source_img=empty
            )
        )
    return T["vision_msgs/msg/Detection2DArray"](
        header=header(ts, stamp, frame_id, True), detections=out
    )


def _by_time(msgs: Sequence[Msg]) -> list[Msg]:
    return sorted(msgs, key=lambda m: m[2])


def write_mcap_cdr(path: Path, ts: Typestore, msgs: Sequence[Msg]) -> Path:
    """ROS 2 MCAP: ``mcap.Writer``, ``ros2msg`` schemas, CDR payloads (``bytes`` go in as is)."""
    return write_ros_mcap(path, ts, _by_time(msgs), chunk_size=64 * 1024, library="logscan-tests")


def write_ros1_bag(path: Path, ts: Typestore, msgs: Sequence[Msg]) -> Path:
    """ROS 1 bag through ``rosbags.rosbag1.Writer`` (definitions stored per connection)."""
    return write_bag1(path, ts, _by_time(msgs))


def write_ros2_bag(path: Path, ts: Typestore, msgs: Sequence[Msg]) -> Path:
    """ROS 2 bag folder (sqlite3) through ``rosbags.rosbag2.Writer``."""
    return write_bag2(path, ts, _by_time(msgs))


def write_mcap_json(path: Path, msgs: Sequence[tuple[str, str, int, dict[str, Any]]]) -> Path:
    """MCAP with JSON channels (the document itself, no ``std_msgs/String`` wrapper)."""
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=64 * 1024, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        schemas: dict[str, int] = {}
        chans: dict[str, int] = {}
        for topic, schema, t, body in sorted(msgs, key=lambda m: m[2]):
            if schema not in schemas:
                schemas[schema] = w.register_schema(schema, "jsonschema", b'{"type": "object"}')
            if topic not in chans:
                chans[topic] = w.register_channel(topic, "json", schemas[schema])
            w.add_message(chans[topic], t, json.dumps(body).encode(), t)
        w.finish()
    return path


def write_mcap_protobuf(path: Path, msgs: Sequence[tuple[str, int, Any]]) -> Path:
    """foxglove protobuf MCAP through ``mcap_protobuf.writer``."""
    from mcap_protobuf.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=64 * 1024)
        for topic, t, msg in sorted(msgs, key=lambda m: m[1]):
            w.write_message(topic, msg, log_time=t, publish_time=t)
        w.finish()
    return path


__all__ = [
    "SEC",
    "T0",
    "VISION_MSGS_ROS1",
    "camera",
    "camera_times",
    "detections",
    "detections_ros1",
    "header",
    "jpeg",
    "lags",
    "ros1_vision_typestore",
    "string",
    "write_mcap_cdr",
    "write_mcap_json",
    "write_mcap_protobuf",
    "write_ros1_bag",
    "write_ros2_bag",
]
