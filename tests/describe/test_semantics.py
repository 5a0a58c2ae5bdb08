"""Standard perception semantics: foxglove texts, label maps, JSON spellings, config mapping."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from logscan.config import load_config
from logscan.describe.semantics import JsonMap, Semantics, load_labels, split_annotation_text
from logscan.errors import ConfigError, DescribeError
from logscan.records import Message


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("person 0.89", ("person", "", 0.89)),
        ("person (0.89)", ("person", "", 0.89)),
        ("person 89%", ("person", "", 0.89)),
        ("car: parked", ("car", "parked", None)),
        ("car: parked 0.7", ("car", "parked", 0.7)),
        ("stop sign | on a billboard | 0.9", ("stop sign", "on a billboard", 0.9)),
        ("stop sign | on a billboard", ("stop sign", "on a billboard", None)),
        ("route 66", ("route 66", "", None)),  # not a score: outside [0, 1]
        ("traffic light", ("traffic light", "", None)),
    ],
)
def test_foxglove_text_forms(text: str, want: tuple[str, str, float | None]) -> None:
    label, predicate, score = split_annotation_text(text)
    assert (label, predicate) == want[:2]
    assert score == pytest.approx(want[2]) if want[2] is not None else score is None


def test_labels_file_one_name_per_line_counts_from_zero(tmp_path: Path) -> None:
    p = tmp_path / "coco.names"
    p.write_text("person\nbicycle\n\ncar\n\n")
    assert load_labels(p) == {"0": "person", "1": "bicycle", "3": "car"}


def test_labels_file_id_name_pairs(tmp_path: Path) -> None:
    p = tmp_path / "labels.txt"
    p.write_text("# our detector\n1: traffic light\n7 stop sign\n12,fire hydrant\n")
    assert load_labels(p) == {"1": "traffic light", "7": "stop sign", "12": "fire hydrant"}


def test_labels_file_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(DescribeError, match=r"'.*nope.txt': cannot read labels file"):
        load_labels(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_text("\n\n")
    with pytest.raises(DescribeError, match="names no class"):
        load_labels(tmp_path / "empty.txt")


def _json(payload: object) -> Message:
    return Message("/p", "std_msgs/msg/String", 5, SimpleNamespace(data=json.dumps(payload)))


@pytest.mark.parametrize(
    ("obj", "phrase", "box"),
    [
        (
            {"label": "car", "predicate": "on the road", "box": [1, 2, 3, 4]},
            "car on the road",
            (1, 2, 3, 4),
        ),
        (
            {"class": "bus", "relation": "at the stop", "bbox": [1, 2, 3, 4]},
            "bus at the stop",
            (1, 2, 3, 4),
        ),
        ({"class_name": "dog", "context": "on the sidewalk"}, "dog on the sidewalk", None),
        ({"category": "van", "attributes": ["parked", "white"]}, "van parked, white", None),
        ({"name": "cone", "description": "knocked over"}, "cone knocked over", None),
        ({"label": "car", "bbox": {"x": 1, "y": 2, "w": 3, "h": 4}}, "car", (1, 2, 4, 6)),
        ({"label": "car", "bbox": {"x0": 1, "y0": 2, "x1": 3, "y1": 4}}, "car", (1, 2, 3, 4)),
        ({"label": "car", "box": [1, 2, 3, 4], "box_format": "xywh"}, "car", (1, 2, 4, 6)),
        ({"label": "car", "box": [2, 3, 2, 2], "box_format": "cxcywh"}, "car", (1, 2, 3, 4)),
        ({"label": 3}, "3", None),
    ],
)
def test_json_key_spellings(obj: dict[str, object], phrase: str, box: tuple | None) -> None:
    ann = Semantics().parse(_json({"stamp_ns": 10, "objects": [obj]}))
    assert ann.error is None and ann.stamp_ns == 10
    (o,) = ann.objects
    assert o.phrase == phrase
    assert o.box == (tuple(float(v) for v in box) if box else None)


def test_json_predicate_keys_win_over_description_and_track_ids_stay_out() -> None:
    ann = Semantics().parse(
        _json(
            {
                "objects": [
                    {
                        "label": "purple block",
                        "predicate": "",
                        "description": "a small cube",
                        "id": 4,
                    }
                ]
            }
        )
    )
    (o,) = ann.objects
    assert o.phrase == "purple block"  # manipulation scenes: description is an attribute
    assert o.attributes["description"] == "a small cube" and o.track_id == "4"


@pytest.mark.parametrize(
    ("payload", "stamp"),
    [
        ({"stamp_ns": 1_500_000_000}, 1_500_000_000),
        ({"frame_stamp_ns": 1_500_000_000}, 1_500_000_000),
        ({"stamp": 1_500_000_000}, 1_500_000_000),
        ({"stamp": {"sec": 1, "nanosec": 500_000_000}}, 1_500_000_000),
        ({"header": {"stamp": {"secs": 1, "nsecs": 500_000_000}}}, 1_500_000_000),
        ({"timestamp": {"sec": 1, "nsec": 500_000_000}}, 1_500_000_000),
        ({"timestamp": 1.5}, 1_500_000_000),  # float seconds
        ({"header": {"stamp": {"sec": 0, "nanosec": 0}}}, None),  # an unfilled header
    ],
)
def test_json_stamp_keys(payload: dict[str, object], stamp: int | None) -> None:
    ann = Semantics().parse(_json({**payload, "objects": []}))
    assert ann.stamp_ns == stamp and ann.error is None


@pytest.mark.parametrize(
    ("data", "error"),
    [
        ("not json at all", "payload is not JSON"),
        ("[1, 2", "payload is not JSON"),
        (json.dumps({"stamp_ns": 1}), "no objects list"),
        (json.dumps({"objects": {"a": 1}}), "objects is not a list"),
    ],
)
def test_unreadable_json_payloads_say_why(data: str, error: str) -> None:
    msg = Message("/p", "std_msgs/msg/String", 5, SimpleNamespace(data=data))
    ann = Semantics().parse(msg)
    assert ann.objects == () and ann.error is not None and error in ann.error


def test_objects_without_a_label_are_counted() -> None:
    ann = Semantics().parse(_json({"objects": [{"kind": "car"}, {"label": "bus"}, 7]}))
    assert [o.label for o in ann.objects] == ["bus"] and ann.skipped_objects == 2


def test_numeric_labels_named_by_the_map_and_reported_when_not() -> None:
    sem = Semantics({"3": "car"})
    ann = sem.parse(_json({"objects": [{"label": "3"}, {"class": 9}, {"label": "tree"}]}))
    assert [o.label for o in ann.objects] == ["car", "9", "tree"]
    assert ann.unnamed_ids == ("9",)


def test_json_map_rejects_unknown_keys_and_bad_formats() -> None:
    with pytest.raises(DescribeError, match="unknown key 'colour'"):
        JsonMap.from_mapping({"colour": "c"})
    with pytest.raises(DescribeError, match="box_format must be one of"):
        JsonMap.from_mapping({"box_format": "yxhw"})
    with pytest.raises(DescribeError, match="dotted path string"):
        JsonMap.from_mapping({"label": 3})


def test_describe_config_labels_and_json_sections(tmp_path: Path) -> None:
    labels = tmp_path / "labels.txt"
    labels.write_text("person\ncar\n")
    cfg_file = tmp_path / "logscan.toml"
    cfg_file.write_text(
        f'[describe.annotations]\nlabels = "{labels}"\n\n'
        '[describe.annotations.json]\nlabel = "obj.type"\nbox_format = "xywh"\n'
    )
    d = load_config(cfg_file).describe
    opts = d.plugin_options("annotations")
    assert opts.labels == str(labels) and opts.json == {"label": "obj.type", "box_format": "xywh"}
    assert opts.tolerance_ms == 0.0  # derived from the log unless set

    from logscan.describe import describer_from_config

    describer = describer_from_config(d)  # the default: relations over these annotations
    assert describer.name == "relations"
    source = describer.source  # type: ignore[attr-defined]
    assert source.semantics.labels == {"0": "person", "1": "car"}
    assert source.semantics.json_map.box_format == "xywh"


@pytest.mark.parametrize(
    ("toml", "match"),
    [
        ('[describe.annotations]\nlabels = "/no/such/labels.txt"\n', "no such labels file"),
        ("[describe.annotations.json]\ncolour = 'x'\n", "unknown key 'colour'"),
        ("[describe.annotations]\ntolerance_ms = -5\n", "tolerance_ms must be >= 0"),
        ('[describe.annotations]\njson_map = "x"\n', r"unknown setting 'json_map'"),
        ('[describe.annotations]\nmatch = "nearest"\n', "match must be auto, stamp, log_time"),
        # the old flat keys are still checked as strictly (with a deprecation warning)
        ('[describe]\nlabels = "/no/such/labels.txt"\n', "no such labels file"),
        ("[describe.json]\ncolour = 'x'\n", "unknown key 'colour'"),
    ],
)
def test_describe_config_errors(tmp_path: Path, toml: str, match: str) -> None:
    cfg_file = tmp_path / "logscan.toml"
    cfg_file.write_text(toml)
    with pytest.raises(ConfigError, match=match):
        load_config(cfg_file)
