"""The committed sample_logs/: every log opens, carries the documented topics and counts,
and its ground truth agrees with the perception topics and with itself."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from samples_reading import SAMPLES, groundtruth, json_topic, messages, perception, topics

from logscan_samplegen.scenarios import DISTRACTOR_BY_NAME, SAMPLE_SET, LogSpec
from logscan_samplegen.writers import ROS_TYPES

pytestmark = pytest.mark.skipif(
    not (SAMPLES / "groundtruth.json").exists(), reason="sample_logs/ not generated"
)

DRIVES = [s for s in SAMPLE_SET if s.domain == "driving"]
MANIPS = [s for s in SAMPLE_SET if s.domain == "manipulation"]
W, H = 320, 240


def _expected_topics(spec: LogSpec) -> dict[str, int]:
    n = int(spec.duration_s * spec.rate_hz)
    if spec.domain == "manipulation":
        return {
            "/camera/top/video" if spec.camera == "h264" else "/camera/top/image/compressed": n,
            "/scene/objects": n,
            "/groundtruth/anomaly": n,
            "/episode/outcome": 1,
            "/task": int(spec.duration_s),
        }
    cam = {"raw": "/camera/front/image_raw", "h264": "/camera/front/video"}.get(
        spec.camera, "/camera/front/image/compressed"
    )
    kind = "detections" if spec.perception == "detections" else "objects"
    out = {
        cam: n,
        f"/perception/{kind}": n,
        f"/perception/noisy/{kind}": n,
        "/groundtruth/anomaly": n,
        "/vehicle/speed": int(spec.duration_s * 20),
    }
    if spec.fmt == "foxglove":
        out["/perception/annotations"] = n
    return out


def test_groundtruth_lists_every_log_in_documented_format() -> None:
    gt = groundtruth()
    assert gt["version"] == 1
    assert set(gt["logs"]) == {s.relpath for s in SAMPLE_SET}
    for rel, entry in gt["logs"].items():
        assert (SAMPLES / rel).exists(), rel
        assert set(entry) == {"domain", "scenario", "anomaly_intervals", "success", "distractor"}
        for a, b in entry["anomaly_intervals"]:
            assert isinstance(a, int) and isinstance(b, int) and a <= b


def test_sample_logs_total_size_under_30_mb() -> None:
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file())
    assert total < 30 * 1024 * 1024, total


def test_sample_logs_cover_every_format_and_camera_type() -> None:
    fmts = {s.fmt for s in SAMPLE_SET}
    assert {"mcap", "db3", "foxglove"} <= fmts and fmts & {"bag", "bag-lz4"}
    assert any(s.camera == "raw" for s in DRIVES)
    assert any(s.camera == "h264" for s in DRIVES) and any(s.camera == "h264" for s in MANIPS)
    assert {s.perception for s in DRIVES} == {"detections", "json"}
    per_class = {
        c: sum(1 for s in DRIVES if s.scenario == c and not s.is_nominal_set)
        for c in {s.scenario for s in DRIVES}
    }
    assert len(per_class) == 5 and min(per_class.values()) >= 2


@pytest.mark.parametrize("spec", SAMPLE_SET, ids=lambda s: s.name)
def test_sample_log_has_expected_topics_and_counts(spec: LogSpec) -> None:
    found = topics(SAMPLES / spec.relpath)
    assert {t: n for t, (_typ, n) in found.items()} == _expected_topics(spec)
    if spec.fmt != "foxglove":
        for topic, (typ, _n) in found.items():
            assert typ in ROS_TYPES.values(), (topic, typ)


def test_sample_logs_open_with_logscan_reader() -> None:
    try:
        from logscan.logs import find_logs, open_log
    except ImportError as err:  # pragma: no cover - logs/ is another issue
        pytest.skip(f"logscan.logs not importable yet: {err}")
    found = {p.relative_to(SAMPLES).as_posix() for p in find_logs(SAMPLES)}
    assert found == {s.relpath for s in SAMPLE_SET}
    for spec in SAMPLE_SET:
        with open_log(SAMPLES / spec.relpath) as log:
            counts = {t.name: t.count for t in log.info.topics}
            roles = {t.name: t.role for t in log.info.topics}
        assert counts == _expected_topics(spec), spec.name
        assert roles["/groundtruth/anomaly"] == "groundtruth"
        assert sum(r == "camera" for r in roles.values()) == 1


def test_logscan_info_cli_reports_every_sample_with_expected_counts() -> None:
    import json

    from typer.testing import CliRunner

    try:
        from logscan.cli import app
    except ImportError as err:  # pragma: no cover - the CLI shell is another issue
        pytest.skip(f"logscan.cli not importable: {err}")
    result = CliRunner().invoke(app, ["info", "--json", str(SAMPLES)])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["errors"] == []
    by_path = {Path(d["path"]).resolve().relative_to(SAMPLES).as_posix(): d for d in doc["logs"]}
    assert set(by_path) == {s.relpath for s in SAMPLE_SET}
    for spec in SAMPLE_SET:
        counts = {t["name"]: t["count"] for t in by_path[spec.relpath]["topics"]}
        assert counts == _expected_topics(spec), spec.name


def _runs(stamped: list[tuple[int, bool]]) -> list[list[int]]:
    out: list[list[int]] = []
    prev: int | None = None
    for t, flag in stamped:
        if flag and (not out or prev is None):
            out.append([t, t])
        elif flag:
            out[-1][1] = t
        prev = t if flag else None
    return out


@pytest.mark.parametrize("spec", DRIVES, ids=lambda s: s.name)
def test_drive_groundtruth_matches_perception_and_intervals(spec: LogSpec) -> None:
    path = SAMPLES / spec.relpath
    gt = json_topic(path, "/groundtruth/anomaly")
    exact = dict(perception(path))
    assert [doc["stamp_ns"] for _t, doc in gt] == list(exact)
    anomalous_predicates = {"on a billboard", "on a poster", "on a truck"}
    for t, doc in gt:
        assert t == doc["stamp_ns"]
        objs = exact[doc["stamp_ns"]]
        for o in objs:
            x0, y0, x1, y1 = o["box"]
            assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H, o
        flagged = [
            o
            for o in objs
            if any(o["phrase"].endswith(" " + p) for p in anomalous_predicates)
            or (spec.scenario == "strange_object" and o["phrase"].startswith(spec.variant + " "))
        ]
        assert doc["in_view"] == bool(flagged), (spec.name, doc)
        if doc["in_view"]:
            assert doc["object"] in {o["phrase"] for o in flagged}
    entry = groundtruth()["logs"][spec.relpath]
    assert entry["anomaly_intervals"] == _runs([(d["stamp_ns"], d["in_view"]) for _t, d in gt])
    frac = sum(d["in_view"] for _t, d in gt) / len(gt)
    if spec.scenario.startswith("nominal"):
        assert frac == 0.0
    else:
        assert 0.2 < frac < 0.6, frac  # in view for only part of the log
        span = sum(b - a for a, b in entry["anomaly_intervals"]) / 1e9
        assert 5.0 <= span <= 12.0, span


def test_nominal_set_holds_only_nominal_logs_distinct_from_evaluated() -> None:
    gt = groundtruth()["logs"]
    for rel, entry in gt.items():
        if rel.startswith("nominal/"):
            assert entry["scenario"] in {"nominal_stop_sign", "nominal_traffic_light", "baseline"}
            assert entry["anomaly_intervals"] == []
    seeds = [s.seed for s in SAMPLE_SET]
    assert len(set(seeds)) == len(seeds)


def test_noisy_perception_differs_from_exact_at_documented_rates() -> None:
    exact_n = noisy_n = swapped = 0
    for spec in DRIVES[:6]:
        path = SAMPLES / spec.relpath
        ex, no = dict(perception(path)), dict(perception(path, noisy=True))
        assert list(ex) == list(no)
        for stamp, objs in ex.items():
            exact_n += len(objs)
            noisy_n += len(no[stamp])
            phrases = {o["phrase"] for o in objs}
            swapped += sum(o["phrase"] not in phrases for o in no[stamp])
    drop = 1 - noisy_n / exact_n
    assert 0.0 < drop < 0.1, drop  # 5 % dropped, partly refilled by 5 %/frame hallucinations
    assert 0.02 < swapped / exact_n < 0.15


@pytest.mark.parametrize("spec", MANIPS, ids=lambda s: s.name)
def test_manip_episode_task_scene_outcome_and_groundtruth_agree(spec: LogSpec) -> None:
    path = SAMPLES / spec.relpath
    (task,) = {m.data for _t, m in messages(path, "/task")}
    match = re.fullmatch(r"put the (\w+) blocks in an? (\w+) bowl", task)
    assert match, task
    block, bowl = match.groups()
    scene = json_topic(path, "/scene/objects")
    gt = json_topic(path, "/groundtruth/anomaly")
    (outcome,) = [d for _t, d in json_topic(path, "/episode/outcome")]
    entry = groundtruth()["logs"][spec.relpath]
    assert outcome["success"] == entry["success"] == spec.success
    assert outcome["reward"] == 1.0 if outcome["success"] else outcome["reward"] < 1.0
    for (_t, doc), (_t2, g) in zip(scene, gt, strict=True):
        assert (doc["block_color"], doc["bowl_color"]) == (block, bowl)
        labels = sorted(o["label"] for o in doc["objects"] if not o["distractor"])
        assert labels == sorted([f"{block} block"] * 2 + [f"{bowl} bowl"] * 2)
        dis = [o for o in doc["objects"] if o["distractor"]]
        assert g["in_view"] == bool(dis) == (entry["distractor"] is not None)
        assert g["anomaly"] == (spec.scenario == "semantic_distractor")
        for o in doc["objects"]:
            x0, y0, x1, y1 = o["box"]
            assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H
    if entry["distractor"]:
        d = DISTRACTOR_BY_NAME[entry["distractor"]]
        imitated = {c for _part, c in d.imitates}
        if spec.scenario == "semantic_distractor":
            assert (block in imitated) or (bowl in imitated)
            assert entry["anomaly_intervals"] == [
                [scene[0][1]["stamp_ns"], scene[-1][1]["stamp_ns"]]
            ]
        else:
            assert not imitated & {block, bowl}
            assert entry["anomaly_intervals"] == []


def test_manip_success_rates_fall_with_distractors() -> None:
    gt = groundtruth()["logs"]
    rate = {}
    for variant in ("baseline", "neutral_distractor", "semantic_distractor"):
        ok = [e["success"] for r, e in gt.items() if r.startswith(f"manip/{variant}")]
        assert len(ok) == 10
        rate[variant] = sum(ok) / len(ok)
    assert rate["baseline"] > rate["neutral_distractor"] > rate["semantic_distractor"]


def test_readme_documents_every_drive_log_and_noise_rate() -> None:
    from logscan_samplegen.perception import NOISE_RATES

    text = (SAMPLES / "README.md").read_text()
    for spec in DRIVES:
        assert f"`{spec.relpath}`" in text, spec.relpath
    for rate in NOISE_RATES.values():
        assert str(rate) in text, rate


@pytest.mark.parametrize("spec", DRIVES, ids=lambda s: s.name)
def test_drive_perception_carries_stable_track_ids_outside_the_phrase(spec: LogSpec) -> None:
    """Track ids (``Detection2D.id`` / ``track_id``) name one object for as long as it is seen."""
    per = perception(SAMPLES / spec.relpath)
    by_track: dict[str, set[str]] = {}
    for _stamp, objs in per:
        for o in objs:
            assert o["track"].isdigit(), o  # every exact report is tracked
            assert o["track"] not in o["phrase"].split(), o
            by_track.setdefault(o["track"], set()).add(o["phrase"])
    assert len(by_track) >= 3
    assert all(len(p) == 1 for p in by_track.values()), by_track


def test_lagged_json_drives_have_no_stamp_a_short_camera_name_and_30_to_160_ms_lag() -> None:
    lagged = [s for s in DRIVES if s.perception_style == "lagged"]
    assert len(lagged) >= 3
    for spec in lagged:
        path = SAMPLES / spec.relpath
        docs = json_topic(path, "/perception/objects")
        stamps = [d["stamp_ns"] for _t, d in json_topic(path, "/groundtruth/anomaly")]
        assert all("stamp_ns" not in d and d["camera"] == "front" for _t, d in docs)
        lags = [(t - s) / 1e6 for (t, _d), s in zip(docs, stamps, strict=True)]
        assert min(lags) >= 30 and max(lags) <= 170 and max(lags) - min(lags) > 60, lags
