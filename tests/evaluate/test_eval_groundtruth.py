"""Ground truth from JSON and CSV sidecars and from /groundtruth/anomaly messages."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from logscan.errors import ConfigError
from logscan.evaluate import GroundTruth, LogTruth, load_groundtruth, match_logs, truth_from_topic
from logscan.evaluate.groundtruth import scenario_from_name

SIDE = {
    "version": 1,
    "logs": {
        "drive/anomalous_stop_sign_01.mcap": {
            "domain": "driving", "scenario": "anomalous_stop_sign",
            "anomaly_intervals": [[5000, 9000], [1000, 2000]], "success": None, "distractor": None,
        },
        "drive/nominal_traffic_light_01": {
            "domain": "driving", "scenario": "nominal_traffic_light",
            "anomaly_intervals": [], "success": None, "distractor": None,
        },
        "manip/semantic_distractor_04.mcap": {
            "domain": "manipulation", "scenario": "semantic_distractor",
            "anomaly_intervals": [[0, 100]], "success": False, "distractor": "spatula with purple head",
        },
    },
}  # fmt: skip

CSV = """log,domain,scenario,start_ns,end_ns,success,distractor
drive/anomalous_stop_sign_01.mcap,driving,anomalous_stop_sign,1000,2000,,
drive/anomalous_stop_sign_01.mcap,driving,anomalous_stop_sign,5000,9000,,
drive/nominal_traffic_light_01,driving,nominal_traffic_light,,,,
manip/semantic_distractor_04.mcap,manipulation,semantic_distractor,0,100,false,spatula with purple head
"""


def test_load_groundtruth_json_parses_and_sorts_intervals(tmp_path: Path) -> None:
    p = tmp_path / "groundtruth.json"
    p.write_text(json.dumps(SIDE))
    gt = load_groundtruth(p)
    a = gt.logs["drive/anomalous_stop_sign_01.mcap"]
    assert a.anomaly_intervals == ((1000, 2000), (5000, 9000)) and a.domain == "driving"
    m = gt.logs["manip/semantic_distractor_04.mcap"]
    assert m.success is False and m.distractor == "spatula with purple head"
    assert gt.source == str(p)


def test_load_groundtruth_csv_equals_json(tmp_path: Path) -> None:
    (tmp_path / "gt.json").write_text(json.dumps(SIDE))
    (tmp_path / "gt.csv").write_text(CSV)
    assert load_groundtruth(tmp_path / "gt.csv").logs == load_groundtruth(tmp_path / "gt.json").logs


def test_groundtruth_to_json_round_trips(tmp_path: Path) -> None:
    (tmp_path / "gt.csv").write_text(CSV)
    gt = load_groundtruth(tmp_path / "gt.csv")
    (tmp_path / "back.json").write_text(json.dumps(gt.to_json()))
    assert load_groundtruth(tmp_path / "back.json").logs == gt.logs


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("log,domain,scenario,start_ns,end_ns\na,flying,x,,\n", "domain must be"),
        ("log,domain,scenario,start_ns,end_ns\na,driving,x,10,5\n", "ends before it starts"),
        ("log,domain,scenario,start_ns,end_ns\na,driving,x,abc,5\n", "integer ns"),
        ("log,domain,scenario\na,driving,x\n", "header lacks"),
        ("log,domain,scenario,start_ns,end_ns\na,driving,x,,\na,driving,y,1,2\n", "disagrees"),
        ("log,domain,scenario,start_ns,end_ns,success\na,driving,x,,,maybe\n", "success must be"),
    ],
)
def test_load_groundtruth_csv_errors_name_file_and_cause(
    tmp_path: Path, text: str, match: str
) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_groundtruth(p)
    assert "bad.csv" in str(info.value) and "\n" not in str(info.value)


def test_load_groundtruth_json_errors(tmp_path: Path) -> None:
    p = tmp_path / "gt.json"
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_groundtruth(p)
    p.write_text(json.dumps({"version": 2, "logs": {}}))
    with pytest.raises(ConfigError, match="unsupported ground truth version"):
        load_groundtruth(p)
    with pytest.raises(ConfigError, match="cannot read ground truth"):
        load_groundtruth(tmp_path / "absent.json")


def _msgs(*points: tuple[int, bool, str | None]) -> list[tuple[int, str]]:
    return [(t, json.dumps({"in_view": v, "kind": k})) for t, v, k in points]


def test_truth_from_topic_runs_of_in_view_become_intervals() -> None:
    msgs = _msgs(
        (0, True, "stop_sign_billboard"), (100, True, "stop_sign_billboard"), (200, False, None),
        (300, False, None), (400, True, "stop_sign_billboard"), (500, True, "stop_sign_billboard"),
    )  # fmt: skip
    lt = truth_from_topic("drive/anomalous_stop_sign_03.mcap", reversed(msgs))
    # an anomaly at the very start and one lasting to the very end of the log
    assert lt.anomaly_intervals == ((0, 100), (400, 500))
    assert (lt.domain, lt.scenario, lt.success) == ("driving", "anomalous_stop_sign", None)


def test_truth_from_topic_none_in_view_and_single_message_run() -> None:
    assert (
        truth_from_topic("d/nominal_stop_sign_01.mcap", _msgs((0, False, None))).anomaly_intervals
        == ()
    )
    lt = truth_from_topic(
        "d/strange_object_01", _msgs((0, False, None), (7, True, "x"), (9, False, None))
    )
    assert lt.anomaly_intervals == ((7, 7),)


def test_truth_from_topic_manipulation_from_kind_and_outcome() -> None:
    lt = truth_from_topic(
        "m/episode_7.mcap",
        _msgs((0, True, "semantic_distractor")),
        json.dumps({"success": True, "reward": 1.0}),
    )
    assert (lt.domain, lt.scenario, lt.success) == ("manipulation", "semantic_distractor", True)
    base = truth_from_topic(
        "m/episode_8.mcap", _msgs((0, False, None)), json.dumps({"success": False})
    )
    assert (base.domain, base.scenario, base.success) == ("manipulation", "baseline", False)


def test_truth_from_topic_anomaly_field_overrides_in_view() -> None:
    neutral = [
        (t, json.dumps({"in_view": True, "anomaly": False, "kind": "neutral_distractor"}))
        for t in (0, 5)
    ]
    lt = truth_from_topic("m/neutral_distractor_02.mcap", neutral, json.dumps({"success": True}))
    assert (lt.scenario, lt.anomaly_intervals) == ("neutral_distractor", ())


def test_truth_from_topic_unknown_name_without_anomaly_is_nominal() -> None:
    quiet = _msgs((0, False, None))
    assert (
        truth_from_topic("nominal/drive_stop_sign_01.mcap", quiet).scenario == "nominal_stop_sign"
    )
    assert truth_from_topic("nominal/parking_lot_01.mcap", quiet).scenario == "nominal_parking_lot"
    assert truth_from_topic("x/drive_03.mcap", _msgs((0, True, "elephant"))).scenario == "drive"


def test_truth_from_topic_prefers_stamp_and_rejects_bad_json() -> None:
    lt = truth_from_topic(
        "d/x.mcap", [(999, json.dumps({"in_view": True, "kind": None, "stamp_ns": 5}))]
    )
    assert lt.anomaly_intervals == ((5, 5),)
    with pytest.raises(ConfigError, match="bad /groundtruth/anomaly message"):
        truth_from_topic("d/x.mcap", [(1, "{}")])


def test_scenario_from_name_drops_suffix_and_digits() -> None:
    assert scenario_from_name("drive/anomalous_stop_sign_01.mcap") == "anomalous_stop_sign"
    assert scenario_from_name("drive/strange_object_02") == "strange_object"
    assert scenario_from_name("x/nominal.bag") == "nominal"


def test_match_logs_by_path_then_unique_basename_then_stem() -> None:
    gt = GroundTruth({
        "a/one.mcap": LogTruth("a/one.mcap", "driving", "s"),
        "b/two.mcap": LogTruth("b/two.mcap", "driving", "s"),
        "c/two.mcap": LogTruth("c/two.mcap", "driving", "s"),
        "three": LogTruth("three", "driving", "s"),
    })  # fmt: skip
    m = match_logs(["a/one.mcap", "x/one.mcap", "x/two.mcap", "y/three.mcap"], gt)
    assert m.matched["a/one.mcap"].log == "a/one.mcap"
    assert m.matched["y/three.mcap"].log == "three"  # by stem: a bag folder named "three"
    # one.mcap is claimed by its exact path; two.mcap has two candidates: neither is guessed
    assert m.unmatched == ("x/one.mcap", "x/two.mcap")
    assert m.missing == ("b/two.mcap", "c/two.mcap")
    assert m.by_basename == ("y/three.mcap",)
    moved = match_logs(["new/one.mcap"], gt)
    assert moved.matched["new/one.mcap"].log == "a/one.mcap" and moved.by_basename == (
        "new/one.mcap",
    )
