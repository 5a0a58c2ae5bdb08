"""Writing the contextual family: track ids or none, the interval, label-only episodes."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "evalgen"))

from logscan_evalgen.camera import CtxDrive  # noqa: E402
from logscan_evalgen.generate import write_drive, write_episode  # noqa: E402
from logscan_evalgen.tasks import episodes  # noqa: E402
from logscan_evalgen.world import drives  # noqa: E402
from logscan_evalgen.write import RosMcap  # noqa: E402

from logscan.describe import context_for, make_describer  # noqa: E402
from logscan.logs import open_log, sample_frames  # noqa: E402


def _drive(name: str, seconds: float | None = None) -> CtxDrive:
    d = next(d for d in drives() if d.name.endswith(name))
    assert isinstance(d, CtxDrive)
    return replace(d, duration_s=seconds) if seconds else d


def _perception(path: Path) -> list[tuple[int, list[dict]]]:
    """(header stamp, detections) of every perception message, decoded from the raw file."""
    store = RosMcap().store
    out = []
    with path.open("rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            if channel.topic == "/perception/front/objects":
                p = json.loads(store.deserialize_cdr(msg.data, schema.name).data)
                st = p["header"]["stamp"]
                out.append((st["sec"] * 10**9 + st["nanosec"], p["detections"]))
            elif channel.topic == "/perception/front/detections":
                m = store.deserialize_cdr(msg.data, schema.name)
                st = m.header.stamp
                dets = [
                    {"id": x.id, "label": x.results[0].hypothesis.class_id} for x in m.detections
                ]
                out.append((st.sec * 10**9 + st.nanosec, dets))
    return out


def _described(path: Path) -> list:  # type: ignore[type-arg]
    describer = make_describer("annotations")
    with open_log(path) as lg:
        cam = lg.info.topics_with_role("camera")[0].name
        return describer.describe(
            list(sample_frames(lg, cam, rate_hz=2.0)), context_for(lg, describer)
        )


@pytest.mark.parametrize(
    ("name", "convention", "ids"),
    [
        ("junction_01", "vision_msgs", True),
        ("junction_03", "vision_msgs", False),
        ("ctx_cone_crossing", "json", True),
        ("junction_02", "json", False),
    ],
)
def test_a_drive_logs_track_ids_or_none_as_declared(
    tmp_path: Path, name: str, convention: str, ids: bool
) -> None:
    d = _drive(name, 4.0)
    assert (d.convention, d.track_ids) == (convention, ids)
    rel, _ = write_drive(d, tmp_path, 0)
    msgs = _perception(tmp_path / rel)
    dets = [x for _t, ds in msgs for x in ds]
    assert len(msgs) == 40 and len(dets) > 100
    if convention == "json":
        assert all(("tracking_id" in x) is ids for x in dets)
    else:
        assert all(bool(x["id"]) is ids for x in dets)
    # logscan's own reader agrees: a track id on every object, or on none
    objs = [o for x in _described(tmp_path / rel) for o in x.objects]
    assert objs and all(bool(o.track_id) is ids for o in objs)


def test_the_interval_is_exactly_the_span_the_contextual_condition_is_in_view(
    tmp_path: Path,
) -> None:
    """An officer signalling stop and a green light, both in view: the interval, and only
    there does the logged perception ever hold the pair."""
    d = _drive("ctx_officer_stop_green")
    rel, truth = write_drive(d, tmp_path, 3)
    ((a, b),) = truth["anomaly_intervals"]
    (t0, t1) = d.anomaly_spans[0]
    stop, green = "police officer signalling stop", "green traffic light"
    with (tmp_path / rel).open("rb") as fh:
        cams = [m.log_time for _s, c, m in make_reader(fh).iter_messages() if "camera" in c.topic]
    assert len(cams) == len(d.times)
    inside = [t for t, lt in zip(d.times, cams, strict=True) if a <= lt <= b]
    assert (inside[0], inside[-1]) == (t0, t1) and len(inside) == round((t1 - t0) * 10) + 1
    assert all(d.holds(t, d.seen(t)) == (t0 <= t <= t1) for t in d.times)
    both = []
    for stamp, dets in _perception(tmp_path / rel):
        # the short style's vision_msgs class ids carry the predicate ("... above the junction")
        labels = [str(x.get("label", x.get("class_name"))) for x in dets]
        has = [any(lab.startswith(w) for lab in labels) for w in (stop, green)]
        both.append((stamp, all(has)))
    assert all(a - 5 * 10**6 <= s <= b for s, yes in both if yes)
    assert sum(yes for _s, yes in both) >= 0.8 * len(inside)
    # before it: the officer at a red light; after it: waving traffic on at green
    assert t0 > 10 and t1 < d.duration_s - 5


@pytest.mark.parametrize(
    ("name", "needs"),
    [
        ("ctx_cone_walking", "traffic cone"),
        ("ctx_mannequin_crosswalk", "pedestrian"),
        ("ctx_static_person_lane", "pedestrian"),
    ],
)
def test_the_span_of_a_moving_cone_or_a_static_person_is_when_it_is_in_view(
    name: str, needs: str
) -> None:
    d = _drive(name)
    ((track, label),) = d.needs
    assert label == needs
    (t0, t1) = d.anomaly_spans[0]
    for t in d.times:
        there = any(s.actor.track == track for s in d.seen(t))
        assert d.holds(t, d.seen(t)) == (there and t <= d.need_window[1])
        assert (t0 <= t <= t1) == d.holds(t, d.seen(t))
    actor = next(a for a in d.actors if a.track == track)
    mid = (t0 + t1) / 2
    if name == "ctx_cone_walking":
        assert d.velocity(actor, mid)[1] == pytest.approx(1.3) and d.ego.v(mid) > 5
    else:  # standing still in the ego lane for >= 8 s while the ego car waits
        waiting = [t for t in d.times if t0 <= t <= t1 and d.ego.v(t) == 0.0]
        assert len(waiting) >= 80 and abs(d.position(actor, mid)[0]) < 1.75
        assert d.velocity(actor, mid) == (0.0, 0.0)


def test_hard_negatives_have_no_interval_and_count_as_nominal(tmp_path: Path) -> None:
    hn = [d for d in drives() if isinstance(d, CtxDrive) and "/hn_" in d.name]
    assert len(hn) == 3 and all(d.scenario.startswith("nominal_hn_") for d in hn)
    assert all(not d.needs and not d.anomaly_spans for d in hn)
    _, truth = write_drive(replace(hn[0], duration_s=2.0), tmp_path, 0)
    assert truth["anomaly_intervals"] == [] and truth["scenario"] == "nominal_hn_officer_red"


def test_a_label_only_episode_logs_class_names_without_colour(tmp_path: Path) -> None:
    e = next(e for e in episodes() if e.name == "eval/manip/ctx_lookalike_01")
    assert e.distractor is not None and e.distractor.colour == e.bowl  # a mug in the bowl's colour
    rel, truth = write_episode(e, tmp_path, 0)
    assert truth["scenario"] == "semantic_distractor" and truth["anomaly_intervals"]
    descs = _described(tmp_path / rel)
    labels = {o.label for x in descs for o in x.objects}
    assert labels == {"block", "bowl", "mug"}
    assert all(not o.predicate for x in descs for o in x.objects)
    assert descs[0].context["bowl_color"] == e.bowl  # the colours: in the instruction only
