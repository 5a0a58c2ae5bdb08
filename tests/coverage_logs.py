"""Real logs for the coverage tests, in conventions logscan's samples do not use.

ROS 2 bag folders (sqlite3 storage, written by ``rosbags.rosbag2.Writer``) with a
raw ``sensor_msgs/Image`` camera (``rgb8``, 10 Hz) on ``/sensors/cam_left/image_color``
and, where asked, JSON perception on ``std_msgs/String`` (``/perception/cam_left/objects``)
published 40 ms after its frame, without any stamp, keys ``class`` and
``relation``; ROS 1 bags with a JPEG camera in which chosen frames are garbage.
Frames are small synthetic road scenes (sky, road, a few coloured boxes), varied
enough for the image detectors to fit on.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from logscan.logs.typestore import ros1_typestore, ros2_typestore
from logscan_samplegen.rosio import RosMsg, write_bag1, write_bag2
from logscan_samplegen.writers import ROS_TYPES, Rec, ros_message

S = 1_000_000_000
T0 = 1_700_000_000 * S
CAMERA = "/sensors/cam_left/image_color"
PERCEPTION = "/perception/cam_left/objects"
W, H = 96, 72
LAG_NS = 40_000_000


def scene(i: int, seed: int = 0, odd: bool = False) -> np.ndarray:
    """Frame ``i``: a road scene with a few boxes; ``odd`` adds a large magenta blob."""
    rng = np.random.default_rng(seed * 10_000 + i)
    img = np.zeros((H, W, 3), dtype=np.uint8)
    img[: H // 2] = (120 + rng.integers(0, 30), 170, 220)
    img[H // 2 :] = (90, 90, 90 + rng.integers(0, 20))
    for _ in range(3):
        x, y = int(rng.integers(0, W - 16)), int(rng.integers(H // 3, H - 12))
        color = tuple(int(c) for c in rng.integers(0, 255, 3))
        cv2.rectangle(img, (x, y), (x + 14, y + 10), color, -1)
    if odd:
        cv2.circle(img, (W // 2, H // 3), 18, (255, 0, 255), -1)
    return img


def _header(ts: Any, t: int, frame_id: str) -> Any:
    Time = ts.types["builtin_interfaces/msg/Time"]
    return ts.types["std_msgs/msg/Header"](stamp=Time(sec=t // S, nanosec=t % S), frame_id=frame_id)


def write_ros2_drive(
    path: Path,
    *,
    seconds: float = 8.0,
    seed: int = 0,
    perception_until_s: float | None = None,
    odd_frames: Sequence[int] = (),
) -> Path:
    """A ROS 2 bag folder: raw camera at 10 Hz, JSON perception until ``perception_until_s``.

    ``perception_until_s=None`` writes no perception topic at all (a camera-only log).
    """
    ts = ros2_typestore()
    n = round(seconds * 10)
    declare = [(CAMERA, "sensor_msgs/msg/Image")]
    if perception_until_s is not None:  # the topic exists even when it has no message
        declare.append((PERCEPTION, "std_msgs/msg/String"))
    msgs: list[RosMsg] = []
    for i in range(n):
        t = T0 + i * S // 10
        img = ts.types["sensor_msgs/msg/Image"](
            header=_header(ts, t, "cam_left_optical_frame"),
            height=H,
            width=W,
            encoding="rgb8",
            is_bigendian=0,
            step=W * 3,
            data=scene(i, seed, odd=i in odd_frames).reshape(-1),
        )
        msgs.append(RosMsg(CAMERA, "sensor_msgs/msg/Image", t, img))
        if perception_until_s is not None and i / 10 < perception_until_s:
            objs = [{"class": "car", "relation": "in the lane ahead"},
                    {"class": "tree", "relation": "beside the road"}]  # fmt: skip
            if i in odd_frames:
                objs.append({"class": "giraffe", "relation": "on the road"})
            msg = ts.types["std_msgs/msg/String"](data=json.dumps({"objects": objs}))
            msgs.append(RosMsg(PERCEPTION, "std_msgs/msg/String", t + LAG_NS, msg))
    msgs.sort(key=lambda m: m.t_ns)
    return write_bag2(path, ts, msgs, declare=declare)


def write_ros1_corrupt(path: Path, *, n: int = 10, corrupt: Sequence[int] = (2, 5)) -> Path:
    """A ROS 1 bag, JPEG camera at 2 Hz (every frame is sampled); frames ``corrupt`` are garbage."""
    ts = ros1_typestore()
    msgs: list[Rec] = []
    for i in range(n):
        t = T0 + i * S // 2
        if i in corrupt:
            data = b"\xff\xd8 not a jpeg at all " + bytes([i]) * 64
        else:
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(scene(i), cv2.COLOR_RGB2BGR))
            assert ok
            data = buf.tobytes()
        msgs.append(Rec("/front_cam/compressed", "jpeg", t, data, stamp_ns=t, frame_id="front"))
    return write_bag1(
        path,
        ts,
        [
            RosMsg(r.topic, ROS_TYPES[r.kind], r.t_ns, ros_message(ts, r, i))
            for i, r in enumerate(msgs)
        ],
    )


__all__ = ["CAMERA", "PERCEPTION", "scene", "write_ros1_corrupt", "write_ros2_drive"]
