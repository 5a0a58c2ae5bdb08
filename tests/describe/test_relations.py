"""The relations stage on label-only perception: boxes and track ids give the context."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import perception_logs as pl
import pytest

from logscan.config import DescribeConfig
from logscan.describe import DESCRIBERS, context_for, describer_from_config, make_describer
from logscan.describe.relations import RelationsDescriber, RelationsOptions, relate_frame
from logscan.errors import ConfigError
from logscan.logs import open_log, sample_frames
from logscan.logs.typestore import ros2_typestore
from logscan.records import SceneDescription, SceneObject

CAM = "/sensors/front/image/compressed"
W, H = 160, 120


def _frames(ts, times):
    ok, buf = cv2.imencode(".jpg", np.full((H, W, 3), 90, np.uint8))
    assert ok
    out = []
    for t in times:
        img = ts.types["sensor_msgs/msg/CompressedImage"](
            header=pl.header(ts, t, "camera_front_optical_frame"),
            format="jpeg",
            data=np.frombuffer(buf.tobytes(), np.uint8),
        )
        out.append((CAM, "sensor_msgs/msg/CompressedImage", t, img))
    return out


def _label_only_log(tmp: Path, carried: bool) -> Path:
    """A drive whose stack logs class names only: a truck moving across the lane, and a
    traffic light whose box lies in the truck's upper part and moves with it (``carried``)
    or hangs still above the road."""
    ts = ros2_typestore()
    times = pl.camera_times(rate_hz=10.0, seconds=4.0)
    msgs = _frames(ts, times)
    for i, t in enumerate(times):
        x = 74.0 + 0.4 * i  # the truck drifts right, within the lane
        dets = [
            ("truck", 0.9, "7", (x, 70.0, 40.0, 30.0)),
            ("tree", 0.8, "8", (10.0, 60.0, 12.0, 30.0)),
        ]
        light = (x, 62.0, 6.0, 12.0) if carried else (100.0, 20.0, 6.0, 12.0)
        dets.append(("traffic light", 0.85, "9", light))
        msgs.append(
            (
                "/perception/front/detections",
                "vision_msgs/msg/Detection2DArray",
                t + 60 * pl.SEC // 1000,
                pl.detections(ts, t, "camera_front_optical_frame", dets),
            )
        )
    return pl.write_mcap_cdr(tmp / ("carried.mcap" if carried else "overhead.mcap"), ts, msgs)


def _describe(path: Path, describer) -> list[SceneDescription]:
    with open_log(path) as lg:
        ctx = context_for(lg, describer)
        frames = list(sample_frames(lg, CAM, rate_hz=2.0))
        # two batches, as a scan sends them: motion must carry across the boundary
        half = len(frames) // 2
        return describer.describe(frames[:half], ctx) + describer.describe(frames[half:], ctx)


def _phrases(descs: list[SceneDescription], label: str) -> list[str]:
    return [o.phrase for d in descs for o in d.objects if o.label == label]


def test_relations_carried_traffic_light_is_on_the_truck_and_moving_with_it(tmp_path: Path) -> None:
    d = RelationsDescriber(make_describer("annotations"))
    descs = _describe(_label_only_log(tmp_path, carried=True), d)
    lights = _phrases(descs, "traffic light")
    assert lights and all(p.startswith("traffic light on the truck") for p in lights)
    # every frame after the first knows the previous boxes, across the batch boundary too
    assert lights[0] == "traffic light on the truck"
    assert all(p == "traffic light on the truck, moving with it" for p in lights[1:])
    assert all(p.endswith("in the ego lane") for p in _phrases(descs, "truck"))
    assert all(p == "tree left of the road" for p in _phrases(descs, "tree"))


def test_relations_overhead_traffic_light_is_above_the_road(tmp_path: Path) -> None:
    d = RelationsDescriber(make_describer("annotations"))
    descs = _describe(_label_only_log(tmp_path, carried=False), d)
    lights = _phrases(descs, "traffic light")
    assert lights and set(lights) == {"traffic light above the road"}
    # relations do not change labels, boxes or the state; they are kept apart too
    plain = _describe(_label_only_log(tmp_path, carried=False), make_describer("annotations"))
    for a, b in zip(descs, plain, strict=True):
        assert a.state == b.state
        assert [(o.label, o.box, o.track_id) for o in a.objects] == [
            (o.label, o.box, o.track_id) for o in b.objects
        ]
    assert descs[0].objects[0].attributes["relations"] == "in the ego lane"


def test_relate_frame_in_front_of_when_boxes_share_the_ground() -> None:
    building = SceneObject("building", box=(0.0, 10.0, 100.0, 80.0))
    person = SceneObject("person", "walking", box=(40.0, 50.0, 50.0, 79.0))
    sign = SceneObject("sign", box=(40.0, 20.0, 60.0, 40.0))
    desc = SceneDescription((building, person, sign), "annotations")
    out = relate_frame(desc, None, {}, RelationsOptions())
    assert [o.phrase for o in out.objects] == [
        "building",
        "person walking, in front of the building",
        "sign on the building",
    ]


def test_relate_frame_no_lane_relations_on_a_table_top() -> None:
    bowl = SceneObject("green bowl", box=(10.0, 10.0, 60.0, 60.0))
    block = SceneObject("red block", box=(20.0, 20.0, 30.0, 30.0))
    low = SceneObject("red block", box=(30.0, 48.0, 40.0, 59.0))  # at the bowl's bottom edge
    desc = SceneDescription((bowl, block, low), "annotations", context={"block_color": "red"})
    out = relate_frame(desc, (192, 144), {}, RelationsOptions())
    assert [o.phrase for o in out.objects] == [
        "green bowl",
        "red block on the green bowl",
        "red block on the green bowl",  # seen from above: never "in front of"
    ]


def test_relate_frame_without_boxes_or_unobserved_is_unchanged() -> None:
    d = SceneDescription((SceneObject("car"),), "annotations")
    assert relate_frame(d, (100, 100), {}, RelationsOptions()) is d
    empty = SceneDescription((), "annotations", state="unmatched")
    assert relate_frame(empty, (100, 100), {}, RelationsOptions()) is empty


def test_relations_from_config_wraps_the_source_and_fingerprints_both() -> None:
    assert "relations" in DESCRIBERS
    cfg = DescribeConfig(
        describer="relations", plugins={"relations": RelationsOptions(horizon=0.3)}
    )
    d = describer_from_config(cfg)
    assert isinstance(d, RelationsDescriber) and d.source.name == "annotations"
    assert d.expensive is False and d.needs_images is False
    other = describer_from_config(DescribeConfig(describer="relations"))
    assert d.fingerprint != other.fingerprint


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"contain": 0.0}, "contain"),
        ({"larger": 0.5}, "larger"),
        ({"lane": "sometimes"}, "lane"),
        ({"source": "relations"}, "itself"),
    ],
)
def test_relations_options_reject_bad_values(kw: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        RelationsOptions(**kw)


def test_relate_frame_moving_with_needs_the_same_displacement() -> None:
    truck = SceneObject("truck", box=(40.0, 40.0, 80.0, 70.0), track_id="1")
    light = SceneObject("traffic light", box=(55.0, 42.0, 61.0, 54.0), track_id="2")
    desc = SceneDescription((truck, light), "annotations")
    moved_together = {"1": (30.0, 40.0, 70.0, 70.0), "2": (45.0, 42.0, 51.0, 54.0)}
    truck_only = {"1": (30.0, 40.0, 70.0, 70.0), "2": (55.0, 42.0, 61.0, 54.0)}
    phrase = {
        name: relate_frame(desc, None, prev, RelationsOptions()).objects[1].phrase
        for name, prev in (("together", moved_together), ("apart", truck_only), ("new", {}))
    }
    assert phrase == {
        "together": "traffic light on the truck, moving with it",
        "apart": "traffic light on the truck",
        "new": "traffic light on the truck",
    }


def test_relations_lane_attribute_gives_a_carried_object_its_carriers_place(tmp_path: Path) -> None:
    descs = _describe(
        _label_only_log(tmp_path, carried=True), RelationsDescriber(make_describer("annotations"))
    )
    lanes = {(o.label, o.attributes.get("lane")) for x in descs for o in x.objects}
    # the light stands on the truck, so it is where the truck is; its text keeps "on the truck"
    assert lanes == {
        ("truck", "ego lane"),
        ("traffic light", "ego lane"),
        ("tree", "left of the road"),
    }


def test_relate_frame_lane_attribute_beside_above_and_follows_a_chain_of_hosts() -> None:
    size = (200, 100)  # horizon at y=40, ego lane around x=100
    # far off (bottom at y=60: the ego lane 100 +- 12 px there, the lane beside it 24 more)
    billboard = SceneObject("billboard", box=(150.0, 42.0, 195.0, 60.0))
    poster = SceneObject("poster", box=(155.0, 44.0, 190.0, 55.0))
    sign = SceneObject("stop sign", box=(160.0, 46.0, 170.0, 52.0))
    light = SceneObject("traffic light", box=(95.0, 10.0, 100.0, 30.0))
    desc = SceneDescription((billboard, poster, sign, light), "annotations")
    out = relate_frame(desc, size, {}, RelationsOptions())
    assert [o.attributes.get("lane") for o in out.objects] == [
        "right of the road",
        "right of the road",  # on the billboard
        "right of the road",  # on the poster on the billboard
        "above the road",
    ]
    assert out.objects[2].phrase == "stop sign on the poster"
    # no place without the image size, and none on a table top
    assert all(
        "lane" not in o.attributes for o in relate_frame(desc, None, {}, RelationsOptions()).objects
    )
    table = SceneDescription((billboard, sign), "annotations", context={"block_color": "red"})
    assert all(
        "lane" not in o.attributes
        for o in relate_frame(table, size, {}, RelationsOptions()).objects
    )


def test_relate_frame_far_away_the_boxs_own_width_decides_the_ego_lane() -> None:
    """Near the horizon the lane wedge is a few pixels wide: an object whose box overlaps
    it is in the lane (the boat of the samples, 9 px left of centre, 16 px wide), one
    whose box lies beside it is not."""
    size = (320, 240)  # horizon at y=96, wedge half-width ~3 px at y=104
    boat = SceneObject("boat", box=(142.8, 95.2, 158.7, 103.7))
    beside = SceneObject("bench", box=(120.0, 98.0, 136.0, 103.7))
    half_in = SceneObject("car", box=(82.0, 150.0, 122.0, 200.0))  # 2 px into the wedge
    out = relate_frame(
        SceneDescription((boat, beside, half_in), "annotations"), size, {}, RelationsOptions()
    )
    assert [o.attributes["lane"] for o in out.objects] == [
        "ego lane",
        "left of the road",
        "ego lane",
    ]


def test_relate_frame_the_lanes_beside_the_ego_lane_are_on_the_road() -> None:
    """One lane width beyond the ego lane's edge is the lane beside it (the samples' elephant
    in the oncoming lane), farther out is beside the road."""
    # horizon at y=40; at y=70 the ego lane is 100 +- 17.5 px, the lanes beside it 35 more
    # (at the bottom row the three lanes fill the image: lane_width 0.35 each)
    size = (200, 100)
    oncoming = SceneObject("elephant", box=(50.0, 50.0, 70.0, 70.0))  # edge 30 px out
    parked = SceneObject("car", box=(140.0, 60.0, 160.0, 70.0))  # edge 40 px out
    kerb = SceneObject("bollard", box=(160.0, 60.0, 163.0, 70.0))  # edge 60 px out: > 52.5
    far = SceneObject("bench", box=(0.0, 62.0, 5.0, 70.0))  # the left edge of the image
    desc = SceneDescription((oncoming, parked, kerb, far), "annotations")
    out = relate_frame(desc, size, {}, RelationsOptions())
    assert [o.attributes["lane"] for o in out.objects] == [
        "left lane",
        "right lane",
        "right of the road",
        "left of the road",
    ]
    assert out.objects[0].phrase == "elephant in the left lane"


def test_relations_motion_ignores_a_previous_frame_older_than_the_gap(tmp_path: Path) -> None:
    """The motion rule compares with the previous described frame only ``motion_gap_s`` back,
    and held seconds count up to ``hold_s``, so a description depends on at most
    ``history_ns`` (their sum) of the log before it."""
    path = _label_only_log(tmp_path, carried=True)
    near = RelationsDescriber(make_describer("annotations"))
    assert near.history_ns == 12_000_000_000  # 2 s gap + 10 s held
    tight = RelationsDescriber(
        make_describer("annotations"), RelationsOptions(source="annotations", motion_gap_s=0.3)
    )
    assert tight.history_ns == 10_300_000_000 and tight.fingerprint != near.fingerprint
    lights = _phrases(_describe(path, tight), "traffic light")  # 2 Hz frames: 0.5 s apart
    assert lights and all(p == "traffic light on the truck" for p in lights)
    with pytest.raises(ConfigError, match="motion_gap_s"):
        RelationsOptions(motion_gap_s=0)
    from logscan.describe.base import history_ns

    assert history_ns(make_describer("annotations")) == 0 and history_ns(near) == 12_000_000_000


def test_relations_over_a_cached_source_relates_cache_hits_too(tmp_path: Path) -> None:
    """With a costly source the scan caches the source's descriptions, not the related ones.
    A first scan saw only the second half of the log (a window task, an interrupted scan);
    a full scan then reads that half from the cache and must still relate its first frame
    to the one before it, as a scan without a cache does."""
    from logscan.cache import Cache
    from logscan.pipeline.cached import cached_map
    from logscan.pipeline.stages import DescribeStage

    path = _label_only_log(tmp_path, carried=True)
    source = make_describer("annotations")
    vars(source)["expensive"] = True  # as a model describer is: cached by frame digest
    calls: list[int] = []
    real = source.describe
    vars(source)["describe"] = lambda fr, ctx: calls.append(len(fr)) or real(fr, ctx)
    d = RelationsDescriber(source)
    cache = Cache(tmp_path / "c.sqlite")

    def scan(batches: list[slice]) -> tuple[list[SceneDescription], int, int]:
        with open_log(path) as lg:
            stage = DescribeStage(d, context_for(lg, d))
            frames = list(sample_frames(lg, CAM, rate_hz=2.0))
            out, computed, hits = [], 0, 0
            for part in batches:
                got, count = cached_map(stage, frames[part], cache)
                out, computed, hits = out + got, computed + count.computed, hits + count.hits
        return out, computed, hits

    with open_log(path) as lg:
        n = len(list(sample_frames(lg, CAM, rate_hz=2.0)))
        reference = _describe(path, RelationsDescriber(make_describer("annotations")))
    half = n // 2
    scan([slice(half, None)])
    full, computed, hits = scan([slice(0, half), slice(half, None)])
    assert (computed, hits) == (half, n - half) and sum(calls) == n  # each frame once
    assert full == reference
    lights = _phrases(full, "traffic light")
    assert lights[0] == "traffic light on the truck"
    assert all(p == "traffic light on the truck, moving with it" for p in lights[1:])
