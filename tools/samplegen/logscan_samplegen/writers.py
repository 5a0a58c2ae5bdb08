"""Write format-neutral records as MCAP (ROS 2 CDR), ROS 1 bag, ROS 2 db3 bag or foxglove MCAP.

Generators produce :class:`Rec` values (a camera JPEG, a raw image, a
detection list, a JSON document, a float); :func:`write_log` turns them into
the format's messages with the real writer libraries (the ROS formats through
:mod:`.rosio`, which the test suite's log makers share). Each log is first
written into a private temporary folder and then copied into place with
:func:`logscan._io.atomic_write_bytes`, so a reader never sees half a log.
Nothing here reads the clock: every byte depends only on the records.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema
from rosbags.typesys.store import Typestore

from logscan._io import atomic_write_bytes
from logscan.errors import OutputError
from logscan.logs.typestore import ros1_typestore, ros2_typestore
from logscan_samplegen.perception import Detected
from logscan_samplegen.rosio import LIBRARY, RosMsg, write_bag1, write_bag2, write_ros_mcap

RecKind = Literal["jpeg", "raw", "h264", "detections", "json", "text", "float32"]

#: ROS message type written for each record kind.
ROS_TYPES: dict[str, str] = {
    "jpeg": "sensor_msgs/msg/CompressedImage",
    "raw": "sensor_msgs/msg/Image",
    "h264": "foxglove_msgs/msg/CompressedVideo",
    "detections": "vision_msgs/msg/Detection2DArray",
    "json": "std_msgs/msg/String",
    "text": "std_msgs/msg/String",
    "float32": "std_msgs/msg/Float32",
}


class SampleWriteError(OutputError):
    """A sample log could not be written."""


@dataclass(frozen=True, slots=True)
class Rec:
    """One message to write. ``stamp_ns`` is the header stamp (camera time) where the type has one."""

    topic: str
    kind: RecKind
    t_ns: int
    value: Any
    stamp_ns: int = 0
    frame_id: str = ""


# ----------------------------------------------------------------- ROS messages


def _header(store: Typestore, stamp_ns: int, frame_id: str, seq: int) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    hdr = store.types["std_msgs/msg/Header"]
    if "seq" in getattr(hdr, "__dataclass_fields__", {}):
        return hdr(seq=seq, stamp=t, frame_id=frame_id)
    return hdr(stamp=t, frame_id=frame_id)


def _detections(store: Typestore, header: Any, dets: Sequence[Detected]) -> Any:
    T = store.types
    out = []
    for d in dets:
        x0, y0, x1, y1 = d.box
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36, dtype=np.float64),
        )
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            # an open-vocabulary stack (OWL-ViT queried with phrases) logs the query as the class
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](
                class_id=d.phrase, score=float(d.score)
            ),
            pose=pose,
        )
        bbox = T["vision_msgs/msg/BoundingBox2D"](
            center=T["vision_msgs/msg/Pose2D"](
                position=T["vision_msgs/msg/Point2D"](x=(x0 + x1) / 2, y=(y0 + y1) / 2), theta=0.0
            ),
            size_x=float(x1 - x0),
            size_y=float(y1 - y0),
        )
        out.append(
            T["vision_msgs/msg/Detection2D"](
                header=header,
                results=[hyp],
                bbox=bbox,
                id=d.track,  # the tracking id
            )
        )
    return T["vision_msgs/msg/Detection2DArray"](header=header, detections=out)


def ros_message(store: Typestore, rec: Rec, seq: int) -> Any:
    """The typestore message object for ``rec``."""
    T = store.types
    if rec.kind == "jpeg":
        hdr = _header(store, rec.stamp_ns, rec.frame_id, seq)
        return T["sensor_msgs/msg/CompressedImage"](
            header=hdr, format="jpeg", data=np.frombuffer(rec.value, dtype=np.uint8)
        )
    if rec.kind == "raw":
        img: np.ndarray = rec.value
        hdr = _header(store, rec.stamp_ns, rec.frame_id, seq)
        h, w = img.shape[:2]
        return T["sensor_msgs/msg/Image"](
            header=hdr,
            height=h,
            width=w,
            encoding="rgb8",
            is_bigendian=0,
            step=w * 3,
            data=np.ascontiguousarray(img).reshape(-1),
        )
    if rec.kind == "h264":  # one H.264 packet (logscan_samplegen.video)
        sec, nsec = divmod(rec.stamp_ns, 1_000_000_000)
        return T["foxglove_msgs/msg/CompressedVideo"](
            timestamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            frame_id=rec.frame_id,
            data=np.frombuffer(rec.value, dtype=np.uint8),
            format="h264",
        )
    if rec.kind == "detections":
        return _detections(store, _header(store, rec.stamp_ns, rec.frame_id, seq), rec.value)
    if rec.kind == "json":
        return T["std_msgs/msg/String"](
            data=json.dumps(rec.value, sort_keys=True, separators=(",", ":"))
        )
    if rec.kind == "text":
        return T["std_msgs/msg/String"](data=str(rec.value))
    if rec.kind == "float32":
        return T["std_msgs/msg/Float32"](data=float(rec.value))
    raise SampleWriteError(f"unknown record kind {rec.kind!r} on topic {rec.topic!r}")


def _topics(recs: Sequence[Rec]) -> dict[str, str]:
    """Topic -> record kind, in first-appearance order; one kind per topic."""
    out: dict[str, str] = {}
    for r in recs:
        if out.setdefault(r.topic, r.kind) != r.kind:
            raise SampleWriteError(
                f"topic {r.topic!r} mixes record kinds {out[r.topic]!r} and {r.kind!r}"
            )
    return out


def _ros_msgs(store: Typestore, recs: Sequence[Rec]) -> list[RosMsg]:
    """``recs`` as typestore messages; ``seq`` counts per topic (the ROS 1 header's too)."""
    seqs: dict[str, int] = {}
    out: list[RosMsg] = []
    for r in recs:
        seq = seqs[r.topic] = seqs.get(r.topic, -1) + 1
        msg = ros_message(store, r, seq)
        out.append(RosMsg(r.topic, ROS_TYPES[r.kind], r.t_ns, msg, r.stamp_ns, seq))
    return out


def _write_mcap_ros2(path: Path, recs: Sequence[Rec]) -> None:
    """A ``ros2``-profile MCAP (see :func:`.rosio.write_ros_mcap`)."""
    store = ros2_typestore()
    _topics(recs)
    write_ros_mcap(path, store, _ros_msgs(store, recs), library=LIBRARY)


def _write_bag1(path: Path, recs: Sequence[Rec], lz4: bool) -> None:
    store = ros1_typestore()
    _topics(recs)
    write_bag1(path, store, _ros_msgs(store, recs), compression="lz4" if lz4 else None)


def _write_bag2(path: Path, recs: Sequence[Rec]) -> None:
    store = ros2_typestore()
    _topics(recs)
    write_bag2(path, store, _ros_msgs(store, recs))


# ----------------------------------------------------------------- foxglove


def _json_schema(title: str) -> bytes:
    return json.dumps({"title": title, "type": "object"}, sort_keys=True).encode()


def _write_foxglove(path: Path, recs: Sequence[Rec]) -> None:
    """foxglove.CompressedImage + foxglove.ImageAnnotations (protobuf) and JSON channels."""
    from foxglove_schemas_protobuf.Color_pb2 import Color
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.Point2_pb2 import Point2
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
    from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
    from google.protobuf.timestamp_pb2 import Timestamp

    def stamp(ns: int) -> Timestamp:
        return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)

    with path.open("wb") as fh:
        w = McapWriter(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="", library=LIBRARY)
        channels: dict[str, int] = {}
        for topic, kind in _topics(recs).items():
            if kind == "jpeg":
                sid = register_schema(w, CompressedImage)
                channels[topic] = w.register_channel(topic, "protobuf", sid)
            elif kind == "detections":
                sid = register_schema(w, ImageAnnotations)
                channels[topic] = w.register_channel(topic, "protobuf", sid)
            elif kind in ("json", "float32"):
                sid = w.register_schema(
                    topic.strip("/").replace("/", "."), "jsonschema", _json_schema(topic)
                )
                channels[topic] = w.register_channel(topic, "json", sid)
            else:
                raise SampleWriteError(
                    f"foxglove sample {path.name!r} cannot carry {kind!r} records ({topic!r})"
                )
        seqs: dict[str, int] = {}
        for r in recs:
            seq = seqs[r.topic] = seqs.get(r.topic, -1) + 1
            if r.kind == "jpeg":
                data = CompressedImage(
                    timestamp=stamp(r.stamp_ns), frame_id=r.frame_id, data=r.value, format="jpeg"
                ).SerializeToString()
            elif r.kind == "detections":
                ann = ImageAnnotations()
                for d in r.value:
                    x0, y0, x1, y1 = d.box
                    ann.points.append(
                        PointsAnnotation(
                            timestamp=stamp(r.stamp_ns),
                            type=PointsAnnotation.LINE_LOOP,
                            points=[
                                Point2(x=x0, y=y0),
                                Point2(x=x1, y=y0),
                                Point2(x=x1, y=y1),
                                Point2(x=x0, y=y1),
                            ],
                            outline_color=Color(r=1.0, g=0.2, b=0.8, a=1.0),
                            thickness=1.0,
                        )
                    )
                    ann.texts.append(
                        TextAnnotation(
                            timestamp=stamp(r.stamp_ns),
                            position=Point2(x=x0, y=max(0.0, y0 - 2)),
                            text=f"{d.label} {d.predicate}".strip(),
                            font_size=9.0,
                            text_color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            background_color=Color(r=0.0, g=0.0, b=0.0, a=0.6),
                        )
                    )
                data = ann.SerializeToString()
            elif r.kind == "float32":
                data = json.dumps({"data": float(r.value)}, sort_keys=True).encode()
            else:
                data = json.dumps(r.value, sort_keys=True, separators=(",", ":")).encode()
            w.add_message(
                channels[r.topic],
                log_time=r.t_ns,
                data=data,
                publish_time=r.stamp_ns or r.t_ns,
                sequence=seq,
            )
        w.finish()


# ----------------------------------------------------------------- entry point


def write_log(target: Path, fmt: str, recs: Sequence[Rec]) -> list[Path]:
    """Write ``recs`` (any order; sorted stably by time here) to ``target`` in ``fmt``.

    ``target`` is the file (``.mcap``/``.bag``) or, for ``db3``, the bag folder.
    Returns the files written.
    """
    ordered = sorted(recs, key=lambda r: r.t_ns)
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".samples-", dir=target.parent) as tmp:
        scratch = Path(tmp) / target.name
        try:
            if fmt == "mcap":
                _write_mcap_ros2(scratch, ordered)
            elif fmt in ("bag", "bag-lz4"):
                _write_bag1(scratch, ordered, lz4=fmt == "bag-lz4")
            elif fmt == "db3":
                _write_bag2(scratch, ordered)
            elif fmt == "foxglove":
                _write_foxglove(scratch, ordered)
            else:
                raise SampleWriteError(f"unknown sample format {fmt!r} for {str(target)!r}")
        except (OSError, ValueError, KeyError) as err:
            raise SampleWriteError(f"cannot write sample log {str(target)!r}: {err}") from err
        written: list[Path] = []
        if scratch.is_dir():
            if target.exists() and not target.is_dir():
                target.unlink()
            if target.is_dir():
                shutil.rmtree(target)
            for f in sorted(scratch.iterdir()):
                atomic_write_bytes(target / f.name, f.read_bytes())
                written.append(target / f.name)
        else:
            atomic_write_bytes(target, scratch.read_bytes())
            written.append(target)
    return written


__all__ = ["ROS_TYPES", "Rec", "SampleWriteError", "write_log"]
