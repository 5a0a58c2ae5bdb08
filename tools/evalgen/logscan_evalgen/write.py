"""A small ROS 2 MCAP writer (rosbags typestore CDR through ``mcap.Writer``) and the messages."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs.typestore import ros2_typestore

LIBRARY = "logscan-evalgen"
T0 = 1_800_000_000 * 10**9
DRIVE_CAM = "/sensors/front_camera/image/compressed"
DROP_P = 0.03


class RosMcap:
    """Collects (topic, type, log time, message) and writes them in log-time order."""

    def __init__(self) -> None:
        self.store = ros2_typestore()
        self.msgs: list[tuple[int, int, str, str, Any]] = []

    def add(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        self.msgs.append((t_ns, len(self.msgs), topic, msgtype, msg))

    def write(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".part")
        with tmp.open("wb") as fh:
            w = McapWriter(fh, compression=CompressionType.ZSTD)
            w.start(profile="ros2", library=LIBRARY)
            schemas: dict[str, int] = {}
            channels: dict[str, int] = {}
            seqs: dict[str, int] = {}
            for _t, _i, topic, typ, _m in sorted(self.msgs):
                if typ not in schemas:
                    text = self.store.generate_msgdef(typ, ros_version=2)[0].encode()
                    schemas[typ] = w.register_schema(typ, "ros2msg", text)
                if topic not in channels:
                    channels[topic] = w.register_channel(topic, "cdr", schemas[typ])
            for t, _i, topic, typ, m in sorted(self.msgs, key=lambda x: (x[0], x[1])):
                seq = seqs[topic] = seqs.get(topic, -1) + 1
                data = bytes(self.store.serialize_cdr(m, typ))
                w.add_message(channels[topic], log_time=t, data=data, publish_time=t, sequence=seq)
            w.finish()
        tmp.replace(path)
        return path

    # -- message builders ---------------------------------------------------
    def header(self, stamp_ns: int, frame_id: str) -> Any:
        T = self.store.types
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
            frame_id=frame_id,
        )

    def image(self, rgb: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85]
        )
        if not ok:
            raise RuntimeError("jpeg encoding failed")
        return self.store.types["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp_ns, frame_id),
            format="jpeg",
            data=np.frombuffer(buf.tobytes(), np.uint8),
        )

    def string(self, text: str) -> Any:
        return self.store.types["std_msgs/msg/String"](data=text)

    def detections(self, stamp_ns: int, frame_id: str, dets: list[dict[str, Any]]) -> Any:
        """``vision_msgs/Detection2DArray``: class_id text, centre+size boxes, the track id in ``id``."""
        T = self.store.types
        g = "geometry_msgs/msg/"
        out = []
        for d in dets:
            x0, y0, x1, y1 = d["box"]
            pose = T[g + "PoseWithCovariance"](
                pose=T[g + "Pose"](
                    position=T[g + "Point"](x=0.0, y=0.0, z=0.0),
                    orientation=T[g + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                covariance=np.zeros(36, np.float64),
            )
            hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=T["vision_msgs/msg/ObjectHypothesis"](
                    class_id=d["class_id"], score=float(d["score"])
                ),
                pose=pose,
            )
            bbox = T["vision_msgs/msg/BoundingBox2D"](
                center=T["vision_msgs/msg/Pose2D"](
                    position=T["vision_msgs/msg/Point2D"](x=(x0 + x1) / 2, y=(y0 + y1) / 2),
                    theta=0.0,
                ),
                size_x=float(x1 - x0),
                size_y=float(y1 - y0),
            )
            out.append(
                T["vision_msgs/msg/Detection2D"](
                    header=self.header(stamp_ns, frame_id), results=[hyp], bbox=bbox, id=d["track"]
                )
            )
        return T["vision_msgs/msg/Detection2DArray"](
            header=self.header(stamp_ns, frame_id), detections=out
        )


def stamp_dict(ns: int) -> dict[str, int]:
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def drive_perception(
    log: RosMcap, convention: str, stamp: int, dets: list[dict[str, Any]], ids: bool = True
) -> tuple[str, str, Any]:
    """(topic, type, message) of one frame's drive perception in ``convention``.

    ``dets``: ``label``, ``pred``, ``box`` (x0, y0, x1, y1), ``track``, ``score``. Without
    ``ids`` the track id is not logged: an empty ``Detection2D.id``, no ``tracking_id``."""
    if convention == "vision_msgs":
        msg = log.detections(
            stamp,
            "camera_front_optical_frame",
            [
                {
                    "class_id": f"{x['label']} {x['pred']}".strip(),
                    "score": x["score"],
                    "box": x["box"],
                    "track": x["track"] if ids else "",
                }
                for x in dets
            ],
        )
        return "/perception/front/detections", "vision_msgs/msg/Detection2DArray", msg
    objs = []
    for x in dets:
        o = {
            "class_name": x["label"],
            "relation": x["pred"],
            "confidence": x["score"],
            "bbox": {
                "x": round(x["box"][0], 1),
                "y": round(x["box"][1], 1),
                "w": round(x["box"][2] - x["box"][0], 1),
                "h": round(x["box"][3] - x["box"][1], 1),
            },
        }
        if ids:
            o["tracking_id"] = x["track"]
        objs.append(o)
    payload = {
        "header": {"stamp": stamp_dict(stamp), "frame_id": "camera_front_optical_frame"},
        "detections": objs,
    }
    return (
        "/perception/front/objects",
        "std_msgs/msg/String",
        log.string(json.dumps(payload, separators=(",", ":"))),
    )


def write_labels(root: Path, logs: dict[str, dict[str, Any]]) -> Path:
    """``groundtruth.json`` in the format ``logscan eval`` reads (``sample_logs``' sidecar form)."""
    path = root / "groundtruth.json"
    path.write_text(json.dumps({"logs": logs}, indent=1, sort_keys=True))
    return path
