"""rosbags type stores with the message types robot logs carry but rosbags lacks.

rosbags ships the core ROS 2 interfaces (``sensor_msgs``, ``std_msgs``...) but
no ``vision_msgs``. We register ``vision_msgs`` (ROS 2 Humble, 4.x layout) from
their ``.msg`` definitions so that readers of old bags without stored
definitions, and the sample-log writers, agree on one layout.
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

VISION_MSGS: dict[str, str] = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\n"
        "vision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\n"
        "string id\n"
    ),
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}


#: Video camera messages (upstream foxglove_msgs and ffmpeg_image_transport_msgs layouts);
#: ``{time}`` is ``builtin_interfaces/Time`` in ROS 2 and ``time`` in ROS 1.
VIDEO_MSGS: dict[str, str] = {
    "foxglove_msgs/msg/CompressedVideo": (
        "{time} timestamp\nstring frame_id\nuint8[] data\nstring format\n"
    ),
    "ffmpeg_image_transport_msgs/msg/FFMPEGPacket": (
        "std_msgs/Header header\nint32 width\nint32 height\nstring encoding\nuint64 pts\n"
        "uint8 flags\nbool is_bigendian\nuint8[] data\n"
    ),
}


def _register_extra(store: Typestore, time: str = "builtin_interfaces/Time") -> Typestore:
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    for name, text in VIDEO_MSGS.items():
        types.update(get_types_from_msg(text.format(time=time), name))
    store.register(types)
    return store


@cache
def ros2_typestore() -> Typestore:
    """ROS 2 Humble types plus ``vision_msgs`` and the video camera messages."""
    return _register_extra(get_typestore(Stores.ROS2_HUMBLE))


@cache
def ros1_typestore() -> Typestore:
    """ROS 1 Noetic types plus ``vision_msgs`` (in the ROS 2 field layout) and video."""
    return _register_extra(get_typestore(Stores.ROS1_NOETIC), time="time")


__all__ = ["VIDEO_MSGS", "VISION_MSGS", "ros1_typestore", "ros2_typestore"]
