"""The annotations describer over real decoded messages (rosbags CDR, protobuf, JSON)."""

from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations

from logscan.describe import AnnotationsDescriber, DescribeContext, make_describer
from logscan.describe.annotations import candidate_topics, parse_task_colors
from logscan.errors import ConfigError, DescribeError
from logscan.logs.typestore import ros2_typestore
from logscan.records import Frame, LogInfo, Message, TopicInfo

CAM = "/camera/front/image/compressed"
SEC = 1_000_000_000


def frame(t_ns: int, stamp_ns: int | None = None) -> Frame:
    return Frame("log.mcap", CAM, t_ns, np.zeros((4, 4, 3), np.uint8), f"d{t_ns}", stamp_ns)


def info(*topics: tuple[str, str, str]) -> LogInfo:
    return LogInfo(
        "log.mcap",
        "mcap-ros2",
        0,
        10 * SEC,
        tuple(TopicInfo(n, t, 1, 0, 10 * SEC, role) for n, t, role in topics),  # type: ignore[arg-type]
    )


def detection_array(stamp_ns: int, dets: list[tuple[str, str, float, tuple[float, ...]]]) -> Any:
    """(class_id, track id, score, (cx, cy, w, h)) per detection."""
    """A Detection2DArray serialised to CDR and decoded back by rosbags (a real decoded message)."""
    ts = ros2_typestore()
    T = ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // SEC, nanosec=stamp_ns % SEC)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    out = []
    for label, pred, score, (cx, cy, w, h) in dets:
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=label, score=score), pose=pose
        )
        bbox = T["vision_msgs/msg/BoundingBox2D"](
            center=T["vision_msgs/msg/Pose2D"](
                position=T["vision_msgs/msg/Point2D"](x=cx, y=cy), theta=0.0
            ),
            size_x=w,
            size_y=h,
        )
        out.append(
            T["vision_msgs/msg/Detection2D"](header=header, results=[hyp], bbox=bbox, id=pred)
        )
    msg = T["vision_msgs/msg/Detection2DArray"](header=header, detections=out)
    name = "vision_msgs/msg/Detection2DArray"
    return ts.deserialize_cdr(ts.serialize_cdr(msg, name), name)


def string_msg(text: str) -> Any:
    ts = ros2_typestore()
    name = "std_msgs/msg/String"
    return ts.deserialize_cdr(ts.serialize_cdr(ts.types[name](data=text), name), name)


def test_detection2darray_matches_nearest_stamp_within_tolerance() -> None:
    topic = "/perception/detections"
    msgs = [
        Message(
            topic,
            "vision_msgs/msg/Detection2DArray",
            t + 5_000_000,
            detection_array(
                t,
                [
                    ("stop sign on a billboard", "7", 0.93, (100.0, 50.0, 20.0, 10.0)),
                    ("car", "track-12", 0.8, (10.0, 10.0, 4.0, 4.0)),
                ],
            ),
        )
        for t in (1 * SEC, 2 * SEC)
    ]
    ctx = DescribeContext(
        info((topic, "vision_msgs/msg/Detection2DArray", "perception")), {topic: msgs}
    )
    out = AnnotationsDescriber(tolerance_ms=100).describe(
        [frame(1 * SEC + 40_000_000, 1 * SEC + 40_000_000), frame(3 * SEC, 3 * SEC)], ctx
    )
    assert len(out) == 2
    first = out[0]
    # Detection2D.id is a track id: kept, never part of the phrase
    assert first.lines == ("stop sign on a billboard", "car")
    assert [o.track_id for o in first.objects] == ["7", "track-12"]
    assert first.objects[0].box == pytest.approx((90.0, 45.0, 110.0, 55.0))
    assert first.objects[0].score == pytest.approx(0.93)
    assert first.source == "annotations" and first.t_ns == 1 * SEC + 40_000_000
    assert first.state == "described" and first.topic == topic
    # nothing within 100 ms of t = 3 s: unmatched (unobserved), not an empty scene
    assert out[1].objects == () and out[1].state == "unmatched" and not out[1].observed


def test_detection2darray_ros1_layout_is_read() -> None:
    topic = "/perception/detections"
    det = SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(secs=1, nsecs=0)),
        results=[SimpleNamespace(id="traffic light", score=0.7)],
        bbox=SimpleNamespace(
            center=SimpleNamespace(x=10.0, y=20.0, theta=0.0), size_x=2.0, size_y=4.0
        ),
    )
    data = SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(secs=1, nsecs=0)), detections=[det]
    )
    ctx = DescribeContext(
        info((topic, "vision_msgs/Detection2DArray", "perception")),
        {topic: [Message(topic, "vision_msgs/Detection2DArray", SEC, data)]},
    )
    (desc,) = AnnotationsDescriber().describe([frame(SEC, SEC)], ctx)
    assert desc.lines == ("traffic light",)
    assert desc.objects[0].box == (9.0, 18.0, 11.0, 22.0)


def test_json_perception_on_string_uses_stamp_ns_and_prefers_exact_topic() -> None:
    exact, noisy = "/perception/objects", "/perception/noisy/objects"
    payload = {
        "stamp_ns": 2 * SEC,
        "camera": CAM,
        "objects": [
            {"label": "stop sign", "predicate": "on a truck", "box": [1, 2, 3, 4], "score": 0.5}
        ],
    }
    bad = dict(payload, objects=[{"label": "tree", "predicate": "", "box": None}])
    ctx = DescribeContext(
        info(
            (noisy, "std_msgs/msg/String", "perception"),
            (exact, "std_msgs/msg/String", "perception"),
        ),
        {
            exact: [
                Message(
                    exact,
                    "std_msgs/msg/String",
                    2 * SEC + 90_000_000,
                    string_msg(json.dumps(payload)),
                )
            ],
            noisy: [Message(noisy, "std_msgs/msg/String", 2 * SEC, string_msg(json.dumps(bad)))],
        },
    )
    (desc,) = make_describer("annotations", topic="").describe([frame(2 * SEC, 2 * SEC)], ctx)
    assert desc.lines == ("stop sign on a truck",)
    assert desc.objects[0].box == (1.0, 2.0, 3.0, 4.0)
    (noisy_desc,) = AnnotationsDescriber(topic=noisy).describe([frame(2 * SEC, 2 * SEC)], ctx)
    assert noisy_desc.lines == ("tree",)


def test_log_time_matching_is_causal_when_messages_have_no_stamp() -> None:
    topic = "/perception/objects"
    text = json.dumps({"objects": [{"label": "bus", "predicate": "on the road"}]})
    ctx = DescribeContext(
        info((topic, "std_msgs/msg/String", "perception")),
        {topic: [Message(topic, "std_msgs/msg/String", 5 * SEC, SimpleNamespace(data=text))]},
    )
    out = AnnotationsDescriber(tolerance_ms=50).describe(
        [frame(5 * SEC - 30_000_000), frame(5 * SEC - 80_000_000), frame(5 * SEC + 30_000_000)],
        ctx,
    )
    # perception arrives after its frame: 30 ms before it matches, 80 ms is out of
    # tolerance, and a frame after the message is not described by it
    assert [d.lines for d in out] == [("bus on the road",), (), ()]
    assert [d.state for d in out] == ["described", "unmatched", "unmatched"]


def test_foxglove_image_annotations_texts_with_boxes() -> None:
    topic = "/perception/annotations"
    ann = ImageAnnotations()
    for label, (x0, y0, x1, y1) in (
        ("stop sign | on a billboard | 0.9", (10, 10, 30, 30)),
        ("car", (50, 50, 90, 80)),
    ):
        pts = ann.points.add()
        pts.timestamp.seconds = 4
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            p = pts.points.add()
            p.x, p.y = x, y
        t = ann.texts.add()
        t.timestamp.seconds = 4
        t.position.x, t.position.y = x0, y0 - 5
        t.text = label
    ctx = DescribeContext(
        info((topic, "foxglove.ImageAnnotations", "perception")),
        {topic: [Message(topic, "foxglove.ImageAnnotations", 4 * SEC + 1, ann)]},
    )
    (desc,) = AnnotationsDescriber().describe([frame(4 * SEC, 4 * SEC)], ctx)
    assert desc.lines == ("stop sign on a billboard", "car")
    assert desc.objects[0].score == pytest.approx(0.9)
    assert desc.objects[1].box == (50.0, 50.0, 90.0, 80.0)


def test_manipulation_scene_and_task_fill_context() -> None:
    scene, task = "/scene/objects", "/task"
    payload = {
        "stamp_ns": SEC,
        "objects": [
            {
                "label": "purple block",
                "predicate": "",
                "description": "a small purple cube",
                "box": [0, 0, 1, 1],
            },
            {
                "label": "spatula with purple head",
                "description": "a kitchen spatula",
                "box": [2, 2, 3, 3],
                "distractor": True,
            },
        ],
    }
    ctx = DescribeContext(
        info((scene, "std_msgs/msg/String", "scene"), (task, "std_msgs/msg/String", "task")),
        {
            scene: [Message(scene, "std_msgs/msg/String", SEC, string_msg(json.dumps(payload)))],
            task: [
                Message(
                    task,
                    "std_msgs/msg/String",
                    0,
                    string_msg("put the purple blocks in a green bowl"),
                )
            ],
        },
    )
    (desc,) = AnnotationsDescriber().describe([frame(SEC, SEC)], ctx)
    assert desc.context == {
        "task": "put the purple blocks in a green bowl",
        "block_color": "purple",
        "bowl_color": "green",
    }
    assert desc.objects[1].attributes == {"description": "a kitchen spatula", "distractor": "true"}


def test_parse_task_colors_variants() -> None:
    assert parse_task_colors("Put the red blocks in a gray bowl.") == {
        "block_color": "red",
        "bowl_color": "gray",
    }
    assert parse_task_colors("place the blue block into the yellow bowl") == {
        "block_color": "blue",
        "bowl_color": "yellow",
    }
    assert parse_task_colors("stack everything") == {}


def test_camera_only_log_gives_no_source_descriptions_not_an_error() -> None:
    plain = info((CAM, "sensor_msgs/msg/CompressedImage", "camera"))
    ctx = DescribeContext(plain, {})
    out = AnnotationsDescriber().describe([frame(SEC), frame(2 * SEC)], ctx)
    assert [d.state for d in out] == ["no_source", "no_source"]
    assert all(d.objects == () and d.topic is None and not d.observed for d in out)
    (link,) = AnnotationsDescriber().links(ctx)
    assert (link.camera, link.topic, link.association, link.match_by) == (CAM, None, "none", "none")
    with pytest.raises(DescribeError, match=r"'log.mcap'.*'/nope' is not in the log"):
        AnnotationsDescriber(topic="/nope").describe([frame(SEC)], ctx)


def test_make_describer_rejects_unknown_names_and_options() -> None:
    with pytest.raises(ConfigError, match="unknown describer 'nope'"):
        make_describer("nope")
    with pytest.raises(ConfigError, match="bad options"):
        make_describer("annotations", colour="red")


def test_json_perception_for_another_camera_is_not_matched() -> None:
    topic = "/perception/objects"
    other = json.dumps({"stamp_ns": SEC, "camera": "/camera/rear", "objects": [{"label": "bus"}]})
    mine = json.dumps({"stamp_ns": SEC, "camera": CAM, "objects": [{"label": "car"}]})
    ctx = DescribeContext(
        info((topic, "std_msgs/msg/String", "perception")),
        {
            topic: [
                Message(topic, "std_msgs/msg/String", SEC, SimpleNamespace(data=t))
                for t in (other, mine)
            ]
        },
    )
    (desc,) = AnnotationsDescriber().describe([frame(SEC, SEC)], ctx)
    assert desc.lines == ("car",)


def test_default_topic_skips_unreadable_perception_types() -> None:
    log = info(
        ("/perception/scene", "foxglove.SceneUpdate", "perception"),
        ("/perception/detections", "vision_msgs/msg/Detection2DArray", "perception"),
    )
    assert candidate_topics(log) == [(0, "/perception/detections")]
