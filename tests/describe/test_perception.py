"""Contract: the annotations describer reads the perception conventions of real stacks.

Each case writes a small real log (mcap, rosbags, mcap_protobuf writers) with a
convention logscan's sample logs do not use, samples it at 2 Hz as a scan does,
and asserts: every camera with perception is observed on >= 95 % of its sampled
frames, the phrases are the objects' (never a track id), and the camera's link
names the topic, association and matching the log calls for.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import perception_logs as pl
import pytest
from perception_logs import SEC

from logscan.describe import AnnotationsDescriber, context_for
from logscan.errors import DescribeError
from logscan.logs import open_log, sample_frames
from logscan.logs.typestore import ros1_typestore, ros2_typestore
from logscan.records import SceneDescription

FRONT = "/camera/front/image_raw/compressed"
REAR = "/camera/rear/image_raw/compressed"
BOX = (40.0, 30.0, 10.0, 8.0)  # cx, cy, w, h


@dataclass(frozen=True)
class Case:
    """One perception convention: how to write it and what a reader must get from it."""

    build: Callable[[Path], Path]
    phrases: dict[str, set[str]]  # camera -> the object phrases its frames show
    association: dict[str, str]  # camera -> expected PerceptionLink.association
    match_by: str
    track_ids: frozenset[str] = frozenset()
    labels: str = ""  # contents of a labels file, when the case needs one
    lag_ms: tuple[float, float] | None = None  # expected measured lag range


def _json_short_name_frame_stamp(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t, lag in zip(times, pl.lags(len(times), 30, 160), strict=True):
        payload = {
            "camera": "front",
            "frame_stamp_ns": t,
            "objects": [{"label": "car", "predicate": "on the road", "box": [1, 2, 30, 20]}],
        }
        msgs.append(pl.string(ts, "/perception/scene", t + lag, payload))
    return pl.write_mcap_cdr(tmp / "short_name.mcap", ts, msgs)


def _json_stamp_sec_nanosec_ros1(tmp: Path) -> Path:
    ts = ros1_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, ros1=True)
    for t in times:
        payload = {
            "stamp": {"sec": t // SEC, "nanosec": t % SEC},
            "camera": FRONT,
            "detections": [
                {
                    "category": "truck",
                    "context": "parked by the road",
                    "box": [10, 10, 5, 5],
                    "box_format": "xywh",
                    "confidence": 0.7,
                }
            ],
        }
        msgs.append(pl.string(ts, "/perception/objects", t + 50_000_000, payload))
    return pl.write_ros1_bag(tmp / "stamp.bag", ts, msgs)


def _one_topic_two_cameras_by_frame_id(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, "camera_front_optical_frame")
    msgs += pl.camera(ts, REAR, [t + 7_000_000 for t in times], "camera_rear_optical_frame")
    for t in times:
        for frame_id, label, off in (
            ("camera_front_optical_frame", "pedestrian", 0),
            ("camera_rear_optical_frame", "bus", 7_000_000),
        ):
            payload = {
                "header": {
                    "stamp": {"sec": (t + off) // SEC, "nanosec": (t + off) % SEC},
                    "frame_id": frame_id,
                },
                "objects": [{"class_name": label, "predicate": "on the crosswalk"}],
            }
            msgs.append(pl.string(ts, "/perception/objects", t + off + 60_000_000, payload))
    return pl.write_mcap_cdr(tmp / "two_cams_frame_id.mcap", ts, msgs)


def _json_timestamp_ros2_bag(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        payload = {
            "timestamp": {"sec": t // SEC, "nsec": t % SEC},
            "objects": [{"name": "cyclist", "relation": "in the bike lane"}],
        }
        msgs.append(pl.string(ts, "/perception/objects", t + 45_000_000, payload))
    return pl.write_ros2_bag(tmp / "timestamp_bag", ts, msgs)


def _json_channels_foxglove(tmp: Path) -> Path:
    import base64

    cam = "/camera/front/image/compressed"
    msgs: list[tuple[str, str, int, dict[str, Any]]] = []
    for i, t in enumerate(pl.camera_times()):
        stamp = {"sec": t // SEC, "nsec": t % SEC}
        img = {"timestamp": stamp, "frame_id": "front", "format": "jpeg"}
        img["data"] = base64.b64encode(pl.jpeg(i)).decode()
        msgs.append((cam, "foxglove.CompressedImage", t, img))
        body = {"stamp": t, "objects": [{"class": "dog", "attributes": ["on the sidewalk"]}]}
        msgs.append(("/perception/objects", "Perception", t + 25_000_000, body))
    return pl.write_mcap_json(tmp / "json_channels.mcap", msgs)


def _lagged_without_stamps(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t, lag in zip(times, pl.lags(len(times), 30, 200, seed=3), strict=True):
        payload = {"objects": [{"label": "traffic cone", "predicate": "on the road"}]}
        msgs.append(pl.string(ts, "/perception/scene", t + lag, payload))
    return pl.write_mcap_cdr(tmp / "lagged.mcap", ts, msgs)


def _two_cameras_per_camera_topics(tmp: Path) -> Path:
    ts = ros1_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, ros1=True) + pl.camera(ts, REAR, times, ros1=True)
    for t in times:
        for topic, label in (("/perception/front/scene", "car"), ("/perception/rear/scene", "van")):
            payload = {"stamp_ns": t, "objects": [{"label": label, "predicate": "behind"}]}
            msgs.append(pl.string(ts, topic, t + 80_000_000, payload))
    return pl.write_ros1_bag(tmp / "per_camera.bag", ts, msgs)


def _vision_msgs_track_ids(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, "camera_front_optical_frame")
    for t in times:
        arr = pl.detections(
            ts,
            t,
            "camera_front_optical_frame",
            [("stop sign", 0.9, "tr5", BOX), ("car", 0.8, "pc0", BOX)],
        )
        msgs.append(
            ("/perception/detections", "vision_msgs/msg/Detection2DArray", t + 40_000_000, arr)
        )
    return pl.write_mcap_cdr(tmp / "tracks.mcap", ts, msgs)


def _numeric_class_ids_ros2(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        arr = pl.detections(ts, t, "cam", [("3", 0.9, "17", BOX), ("0", 0.6, "18", BOX)])
        msgs.append(
            ("/detector/detections", "vision_msgs/msg/Detection2DArray", t + 70_000_000, arr)
        )
    return pl.write_ros2_bag(tmp / "numeric_bag", ts, msgs)


def _numeric_class_ids_ros1_int64(tmp: Path) -> Path:
    ts = pl.ros1_vision_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, ros1=True)
    for t in times:
        arr = pl.detections_ros1(ts, t, "cam", [(2, 0.9, BOX), (7, 0.5, BOX)])
        msgs.append(("/detections", "vision_msgs/msg/Detection2DArray", t + 90_000_000, arr))
    return pl.write_ros1_bag(tmp / "numeric_ros1.bag", ts, msgs)


def _per_detection_headers_only(tmp: Path) -> Path:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        arr = pl.detections(ts, t, "cam", [("deer", 0.7, "a81f", BOX)], array_stamp=False)
        msgs.append(("/detector/objects", "vision_msgs/msg/Detection2DArray", t + 120_000_000, arr))
    return pl.write_mcap_cdr(tmp / "det_headers.mcap", ts, msgs)


def _foxglove_texts(tmp: Path) -> Path:
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations

    cam = "/camera/front/image/compressed"
    out: list[tuple[str, int, Any]] = []
    for i, t in enumerate(pl.camera_times()):
        img = CompressedImage(format="jpeg", data=pl.jpeg(i), frame_id="front")
        img.timestamp.FromNanoseconds(t)
        out.append((cam, t, img))
        ann = ImageAnnotations()
        for _text, (x0, y0, x1, y1) in (
            ("person 0.89", (2, 2, 10, 20)),
            ("car (0.7)", (12, 4, 30, 14)),
            ("bicycle: parked 0.6", (1, 16, 8, 23)),
        ):
            pts = ann.points.add()
            pts.timestamp.FromNanoseconds(t)
            for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
                p = pts.points.add()
                p.x, p.y = x, y
        for text, (x, y) in (
            ("bicycle: parked 0.6", (1, 15)),
            ("person 0.89", (2, 1)),
            ("car (0.7)", (12, 3)),
        ):
            tx = ann.texts.add()
            tx.timestamp.FromNanoseconds(t)
            tx.position.x, tx.position.y = x, y
            tx.text = text
        out.append(("/annotations", t + 35_000_000, ann))
    return pl.write_mcap_protobuf(tmp / "foxglove.mcap", out)


CASES: dict[str, Case] = {
    "json-short-camera-name-frame_stamp_ns": Case(
        _json_short_name_frame_stamp, {FRONT: {"car on the road"}}, {FRONT: "name"}, "stamp"
    ),
    "json-stamp-sec-nanosec-ros1-bag": Case(
        _json_stamp_sec_nanosec_ros1,
        {FRONT: {"truck parked by the road"}},
        {FRONT: "topic"},
        "stamp",
        lag_ms=(49, 51),
    ),
    "json-one-topic-two-cameras-by-frame_id": Case(
        _one_topic_two_cameras_by_frame_id,
        {FRONT: {"pedestrian on the crosswalk"}, REAR: {"bus on the crosswalk"}},
        {FRONT: "frame_id", REAR: "frame_id"},
        "stamp",
    ),
    "json-timestamp-ros2-bag": Case(
        _json_timestamp_ros2_bag, {FRONT: {"cyclist in the bike lane"}}, {FRONT: "single"}, "stamp"
    ),
    "json-channel-stamp-int-attributes-list": Case(
        _json_channels_foxglove,
        {"/camera/front/image/compressed": {"dog on the sidewalk"}},
        {"/camera/front/image/compressed": "single"},
        "stamp",
        lag_ms=(24, 26),
    ),
    "json-no-stamp-lag-30-200ms": Case(
        _lagged_without_stamps,
        {FRONT: {"traffic cone on the road"}},
        {FRONT: "single"},
        "log_time",
        lag_ms=(30, 200),
    ),
    "json-two-cameras-per-camera-topics": Case(
        _two_cameras_per_camera_topics,
        {FRONT: {"car behind"}, REAR: {"van behind"}},
        {FRONT: "pattern", REAR: "pattern"},
        "stamp",
    ),
    "vision_msgs-track-ids": Case(
        _vision_msgs_track_ids,
        {FRONT: {"stop sign", "car"}},
        {FRONT: "frame_id"},
        "stamp",
        frozenset({"tr5", "pc0"}),
    ),
    "vision_msgs-numeric-class-ids-ros2-labels-file": Case(
        _numeric_class_ids_ros2,
        {FRONT: {"motorcycle", "person"}},
        {FRONT: "frame_id"},
        "stamp",
        frozenset({"17", "18"}),
        labels="person\nbicycle\ncar\nmotorcycle\n",
    ),
    "vision_msgs-ros1-int64-class-ids-labels-pairs": Case(
        _numeric_class_ids_ros1_int64,
        {FRONT: {"car", "truck"}},
        {FRONT: "frame_id"},
        "stamp",
        labels="# id name\n2 car\n7 truck\n",
    ),
    "vision_msgs-per-detection-headers-only": Case(
        _per_detection_headers_only,
        {FRONT: {"deer"}},
        {FRONT: "frame_id"},
        "stamp",
        frozenset({"a81f"}),
        lag_ms=(119, 121),
    ),
    "foxglove-texts-label-score": Case(
        _foxglove_texts,
        {"/camera/front/image/compressed": {"person", "car", "bicycle parked"}},
        {"/camera/front/image/compressed": "single"},
        "stamp",
    ),
}


def describe_log(
    path: Path, describer: AnnotationsDescriber
) -> tuple[dict[str, list[SceneDescription]], dict[str, Any]]:
    """Describe every camera of a log the way a scan does: 2 Hz frames, one context."""
    with open_log(path) as lg:
        ctx = context_for(lg, describer)
        out = {
            cam.name: describer.describe(list(sample_frames(lg, cam.name, rate_hz=2.0)), ctx)
            for cam in lg.info.topics_with_role("camera")
        }
        links = {link.camera: link for link in describer.links(ctx)}
    return out, links


@pytest.mark.parametrize("name", sorted(CASES))
def test_convention_is_read_with_full_coverage(name: str, tmp_path: Path) -> None:
    case = CASES[name]
    path = case.build(tmp_path)
    labels = None
    if case.labels:
        labels = tmp_path / "labels.txt"
        labels.write_text(case.labels)
    descs, links = describe_log(path, AnnotationsDescriber(labels=labels))
    assert set(descs) == set(case.phrases)
    for cam, want in case.phrases.items():
        got = descs[cam]
        assert len(got) >= 18, f"{cam}: only {len(got)} sampled frames"
        observed = [d for d in got if d.observed]
        assert len(observed) >= 0.95 * len(got), (
            f"{name} {cam}: {len(observed)}/{len(got)} observed, states "
            f"{sorted({d.state for d in got})}, link {links[cam]}"
        )
        assert all(d.state == "described" for d in observed)
        phrases = {line for d in observed for line in d.lines}
        assert phrases == want
        for d in observed:
            for obj in d.objects:
                assert not set(obj.phrase.split()) & case.track_ids, obj.phrase
        if case.track_ids:
            assert {o.track_id for d in observed for o in d.objects} == case.track_ids
        link = links[cam]
        assert link.association == case.association[cam]
        assert link.match_by == case.match_by
        assert link.topic is not None and all(d.topic == link.topic for d in got)
        assert not [w for w in link.warnings if "numeric class ids" in w]
        if case.lag_ms is not None:
            assert link.lag_ns is not None
            assert case.lag_ms[0] <= link.lag_ns / 1e6 <= case.lag_ms[1]


def test_numeric_class_ids_without_labels_are_numbers_with_one_warning(tmp_path: Path) -> None:
    path = _numeric_class_ids_ros2(tmp_path)
    descs, links = describe_log(path, AnnotationsDescriber())
    assert {line for d in descs[FRONT] for line in d.lines} == {"3", "0"}
    notes = [w for link in links.values() for w in link.warnings if "numeric class ids" in w]
    assert len(notes) == 1
    assert "0, 3" in notes[0] and "labels" in notes[0] and str(path) in notes[0]


def test_box_forms_of_json_perception(tmp_path: Path) -> None:
    path = _json_stamp_sec_nanosec_ros1(tmp_path)
    descs, _ = describe_log(path, AnnotationsDescriber())
    obj = descs[FRONT][0].objects[0]
    assert obj.box == (10.0, 10.0, 15.0, 15.0)  # [x, y, w, h] with box_format "xywh"
    assert obj.score == pytest.approx(0.7)


def test_foxglove_texts_get_their_nearest_boxes_and_scores(tmp_path: Path) -> None:
    path = _foxglove_texts(tmp_path)
    descs, _ = describe_log(path, AnnotationsDescriber())
    objs = {o.phrase: o for o in descs["/camera/front/image/compressed"][0].objects}
    assert objs["person"].score == pytest.approx(0.89)
    assert objs["person"].box == (2.0, 2.0, 10.0, 20.0)
    assert objs["car"].box == (12.0, 4.0, 30.0, 14.0)
    assert objs["bicycle parked"].box == (1.0, 16.0, 8.0, 23.0)


def _stopping_perception(tmp: Path, *, stamps: bool) -> Path:
    """Perception for the first 4 s of a 10 s drive, then none (a crashed detector)."""
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times[:40]:
        payload: dict[str, Any] = {"objects": []} if t < times[20] else {"objects": ["car"]}
        if stamps:
            payload["stamp_ns"] = t
        msgs.append(pl.string(ts, "/perception/scene", t + 60_000_000, payload))
    return pl.write_mcap_cdr(tmp / "stops.mcap", ts, msgs)


@pytest.mark.parametrize("stamps", [True, False], ids=["stamp", "log_time"])
def test_frames_after_perception_stops_are_unmatched_not_empty(
    tmp_path: Path, stamps: bool
) -> None:
    descs, links = describe_log(
        _stopping_perception(tmp_path, stamps=stamps), AnnotationsDescriber()
    )
    states = [d.state for d in descs[FRONT]]
    # 0-2 s: messages with no objects (an observed empty road), 2-4 s: a car, then nothing
    assert states[:4] == ["empty"] * 4
    assert states[4:8] == ["described"] * 4
    assert set(states[9:]) == {"unmatched"}
    assert all(d.objects == () and not d.observed for d in descs[FRONT][9:])
    assert links[FRONT].match_by == ("stamp" if stamps else "log_time")


def test_camera_only_log_is_described_as_no_source(tmp_path: Path) -> None:
    ts = ros2_typestore()
    path = pl.write_mcap_cdr(tmp_path / "cam.mcap", ts, pl.camera(ts, FRONT, pl.camera_times()))
    descs, links = describe_log(path, AnnotationsDescriber())
    assert {d.state for d in descs[FRONT]} == {"no_source"} and len(descs[FRONT]) >= 20
    assert links[FRONT].topic is None and links[FRONT].association == "none"


def test_untied_perception_topic_in_a_two_camera_log_is_a_warning(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times) + pl.camera(ts, REAR, times)
    for t in times:
        msgs.append(pl.string(ts, "/perception/scene", t, {"camera": "left", "objects": ["x"]}))
    descs, links = describe_log(
        pl.write_mcap_cdr(tmp_path / "l.mcap", ts, msgs), AnnotationsDescriber()
    )
    assert {d.state for cam in (FRONT, REAR) for d in descs[cam]} == {"no_source"}
    notes = [w for link in links.values() for w in link.warnings]
    assert len(notes) == 1
    assert "'/perception/scene'" in notes[0] and "cannot be tied to a camera" in notes[0]
    assert "'left'" in notes[0] and "l.mcap" in notes[0]


def test_configured_per_camera_topic_pattern(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times) + pl.camera(ts, REAR, times)
    for t in times:
        for cam, label in (("front", "car"), ("rear", "van")):
            msgs.append(
                pl.string(
                    ts, f"/stack/{cam}/objs", t + 10_000_000, {"stamp_ns": t, "objects": [label]}
                )
            )
    path = pl.write_mcap_cdr(tmp_path / "p.mcap", ts, msgs)
    descs, links = describe_log(path, AnnotationsDescriber(topic="/stack/{camera}/objs"))
    assert {line for d in descs[FRONT] for line in d.lines} == {"car"}
    assert {line for d in descs[REAR] for line in d.lines} == {"van"}
    assert links[REAR].topic == "/stack/rear/objs" and links[REAR].association == "pattern"


def test_unreadable_payloads_are_counted_and_warned(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for i, t in enumerate(times):
        body: Any = "{truncated" if i % 10 == 3 else {"stamp_ns": t, "objects": [{"label": "car"}]}
        msgs.append(pl.string(ts, "/perception/objects", t + 5_000_000, body))
    descs, links = describe_log(
        pl.write_mcap_cdr(tmp_path / "u.mcap", ts, msgs), AnnotationsDescriber()
    )
    assert all(d.state == "described" for d in descs[FRONT])  # the readable 90 % still serve
    (note,) = [w for w in links[FRONT].warnings if "unreadable" in w]
    assert "10 of 100 messages" in note and "'/perception/objects'" in note and "u.mcap" in note


def test_undecodable_perception_messages_are_counted_not_fatal(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for i, t in enumerate(times):
        arr: Any = pl.detections(ts, t, "cam", [("car", 0.9, "", BOX)])
        if i % 25 == 7:
            arr = b"\x00\x01garbage"  # a truncated CDR payload
        msgs.append(
            ("/perception/detections", "vision_msgs/msg/Detection2DArray", t + 9_000_000, arr)
        )
    descs, links = describe_log(
        pl.write_mcap_cdr(tmp_path / "bad.mcap", ts, msgs), AnnotationsDescriber()
    )
    assert {d.state for d in descs[FRONT]} == {"described"}
    (note,) = [w for w in links[FRONT].warnings if "could not be decoded" in w]
    assert "4 messages on '/perception/detections'" in note and "bad.mcap" in note


def test_messages_whose_objects_have_no_readable_label_observe_nothing(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        body = {"stamp_ns": t, "objects": [{"kind": "car"}, {"kind": "bus"}]}
        msgs.append(pl.string(ts, "/perception/objects", t + 5_000_000, body))
    descs, links = describe_log(
        pl.write_mcap_cdr(tmp_path / "k.mcap", ts, msgs), AnnotationsDescriber()
    )
    # not an empty road: the objects were there and could not be read
    assert {d.state for d in descs[FRONT]} == {"unmatched"}
    (note,) = [w for w in links[FRONT].warnings if "without a readable label" in w]
    assert "200 objects" in note and "[describe.annotations.json] label" in note


def test_json_fields_mapped_by_dotted_paths(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        body = {
            "meta": {"t": t},
            "result": {
                "items": [{"obj": {"type": "scooter", "where": "on the sidewalk"}, "p": 0.4}]
            },
        }
        msgs.append(pl.string(ts, "/perception/custom", t + 5_000_000, body))
    path = pl.write_mcap_cdr(tmp_path / "m.mcap", ts, msgs)
    plain, plain_links = describe_log(path, AnnotationsDescriber())
    assert {d.state for d in plain[FRONT]} == {"unmatched"}  # nothing readable, and said so
    assert any("no objects list" in w for w in plain_links[FRONT].warnings)
    mapping = {
        "objects": "result.items",
        "label": "obj.type",
        "predicate": "obj.where",
        "score": "p",
        "stamp": "meta.t",
    }
    descs, links = describe_log(path, AnnotationsDescriber(json_map=mapping))
    assert {line for d in descs[FRONT] for line in d.lines} == {"scooter on the sidewalk"}
    assert all(d.state == "described" for d in descs[FRONT])
    assert descs[FRONT][0].objects[0].score == pytest.approx(0.4)
    assert links[FRONT].match_by == "stamp" and not links[FRONT].warnings


def test_match_log_time_for_stacks_that_stamp_with_their_publish_time(tmp_path: Path) -> None:
    ts = ros2_typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times)
    for t, lag in zip(times, pl.lags(len(times), 30, 160, seed=5), strict=True):
        body = {"stamp_ns": t + lag, "objects": [{"label": "car"}]}  # stamped at publish
        msgs.append(pl.string(ts, "/perception/objects", t + lag, body))
    path = pl.write_mcap_cdr(tmp_path / "pub.mcap", ts, msgs)
    descs, links = describe_log(path, AnnotationsDescriber(match="log_time"))
    assert links[FRONT].match_by == "log_time"
    assert links[FRONT].lag_ns is not None and 30e6 <= links[FRONT].lag_ns <= 160e6
    assert sum(d.observed for d in descs[FRONT]) >= 0.95 * len(descs[FRONT])
    with pytest.raises(DescribeError, match="match must be one of"):
        AnnotationsDescriber(match="nearest")
