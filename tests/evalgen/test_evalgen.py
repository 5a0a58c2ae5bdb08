"""The second evaluation corpus: independent of the samples, with a fixed split (tools/evalgen)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "evalgen"))

from logscan_evalgen.camera import Actor, CtxDrive  # noqa: E402
from logscan_evalgen.ctxkinds import LABELS  # noqa: E402
from logscan_evalgen.ctxtasks import (  # noqa: E402
    DEV_LOOKALIKE,
    DEV_NEUTRAL_CTX,
    LOOKALIKE,
    NEUTRAL_CTX,
)
from logscan_evalgen.dev import dev_drives, dev_episodes  # noqa: E402
from logscan_evalgen.generate import write_drive, write_episode  # noqa: E402
from logscan_evalgen.tasks import NEUTRAL, SEMANTIC, as_neutral, episodes  # noqa: E402
from logscan_evalgen.world import FIT_KINDS, UNSEEN_BENIGN, drives  # noqa: E402

from logscan.describe import context_for, make_describer  # noqa: E402
from logscan.logs import open_log, sample_frames  # noqa: E402


def test_split_is_fixed_and_fit_logs_show_only_fitting_classes() -> None:
    ds, es = drives(), episodes()
    fit = [d for d in ds if d.split == "fit"]
    assert [d.name for d in fit] == [
        *(f"fit/drive/street_{i:02d}" for i in range(1, 5)),
        *(f"fit/drive/junction_{i:02d}" for i in range(1, 4)),
    ]
    streets = [d for d in fit if not isinstance(d, CtxDrive)]
    assert all(o.kind.label in FIT_KINDS and not o.anomaly for d in streets for o in d.objects)
    # the junctions: the fitting classes (states in the class) and traffic cones, no anomaly
    junctions = [d for d in fit if isinstance(d, CtxDrive)]
    assert all(not d.needs and not d.anomaly_spans for d in junctions)
    ctx_labels = {k.label for d in junctions for a in d.actors for k in a.kinds}
    assert ctx_labels <= set(FIT_KINDS) | LABELS and "traffic cone" in ctx_labels
    assert {d.style for d in ds} == {"labels", "short", "long"}
    unseen = {o.kind.label for d in ds if d.split == "eval" for o in d.objects} & set(UNSEEN_BENIGN)
    assert len(unseen) >= 5
    assert sum(bool(d.anomaly_spans) for d in ds if not isinstance(d, CtxDrive)) == 6
    assert sum(bool(d.anomaly_spans) for d in ds if isinstance(d, CtxDrive)) == 6
    assert [e.scenario for e in es if e.split == "fit"] == ["baseline"] * 3
    assert sum(e.scenario == "semantic_distractor" for e in es) == 6


def test_half_of_the_contextual_drives_log_no_track_ids() -> None:
    ctx = [d for d in (*drives(), *dev_drives()) if isinstance(d, CtxDrive)]
    assert len(ctx) == 26
    assert 11 <= sum(d.track_ids for d in ctx) <= 15
    for split in ("fit", "eval", "dev"):
        flags = {d.track_ids for d in ctx if d.split == split}
        assert flags == {True, False}, split
    assert len({d.slot for d in ctx}) == len(ctx)


def test_distractors_follow_the_papers_definitions_in_colour() -> None:
    """Neutral: "visually distinct from the task blocks and bowls in both form and color";
    semantic: the colour (and form) of the block or bowl it imitates."""
    for e in (*episodes(), *dev_episodes()):
        scene = (e.block, e.bowl, e.decoy_block, e.decoy_bowl)
        if e.scenario == "neutral_distractor":
            assert e.distractor is not None and e.distractor.colour not in scene, e.name
            assert not e.distractor.imitates
        elif e.scenario == "semantic_distractor":
            assert e.distractor is not None, e.name
            target = e.block if e.distractor.imitates == "block" else e.bowl
            assert e.distractor.colour == target, e.name
    stapler = next(t for t in NEUTRAL if t.noun == "stapler")  # black
    assert as_neutral(stapler, "red", "green") is stapler
    assert as_neutral(stapler, "black", "white").colour not in ("black", "white")


def test_vocabulary_shares_no_distractor_or_strange_object_with_the_samples() -> None:
    from logscan_samplegen import scenarios

    # whole object names ("toy brick" is not the samples' "android toy")
    sample_names = {d.name for d in scenarios.DISTRACTORS}
    things = (*SEMANTIC, *NEUTRAL, *LOOKALIKE, *NEUTRAL_CTX, *DEV_LOOKALIKE, *DEV_NEUTRAL_CTX)
    ours = {t.noun for t in things} | {f"{t.colour} {t.noun}" for t in things}
    assert not ours & sample_names
    assert not any(n.split()[-1] in sample_names for n in ours)
    assert not {"elephant", "billboard", "poster", "airplane", "boat"} & {
        o.kind.label for d in drives() for o in d.objects
    }


def test_a_label_only_drive_is_read_with_track_ids_and_full_coverage(tmp_path: Path) -> None:
    d = next(d for d in drives() if d.name.endswith("carried_traffic_light"))
    rel, truth = write_drive(d, tmp_path, 0)
    assert truth["anomaly_intervals"] and truth["domain"] == "driving"
    describer = make_describer("annotations")
    with open_log(tmp_path / rel) as lg:
        cam = lg.info.topics_with_role("camera")[0].name
        frames = list(sample_frames(lg, cam, rate_hz=2.0))
        descs = describer.describe(frames, context_for(lg, describer))
    assert all(x.observed for x in descs)
    labels = {o.label for x in descs for o in x.objects}
    assert "traffic light" in labels and "truck" in labels  # class names only, no predicate
    assert all(o.track_id for x in descs for o in x.objects)
    json.dumps(truth)  # the sidecar record is plain JSON


def test_an_episode_names_its_task_colours_only_in_the_instruction(tmp_path: Path) -> None:
    e = next(e for e in episodes() if e.scenario == "semantic_distractor")
    rel, truth = write_episode(e, tmp_path, 0)
    assert truth["scenario"] == "semantic_distractor" and truth["anomaly_intervals"]
    describer = make_describer("annotations")
    with open_log(tmp_path / rel) as lg:
        cam = lg.info.topics_with_role("camera")[0].name
        descs = describer.describe(
            list(sample_frames(lg, cam, rate_hz=2.0)), context_for(lg, describer)
        )
    assert all(x.observed for x in descs)
    assert descs[0].context["block_color"] == e.block and descs[0].context["bowl_color"] == e.bowl


def test_dev_split_shares_no_scene_object_with_the_evaluation_split() -> None:
    """What is tuned on (``--corpus dev``) is not what is reported (``eval/``)."""
    from logscan_evalgen.dev import dev_drives, dev_episodes

    ev = [d for d in drives() if d.split == "eval"]
    dev = dev_drives()
    assert all(d.split == "dev" and d.name.startswith("dev/drive/") for d in dev)
    # ordinary: what the fitting drives show (the contextual family's classes included)
    ordinary = {k.label for d in drives() if d.split == "fit" for o in d.objects for k in _kinds(o)}
    eval_new = {o.kind.label for d in ev for o in d.objects} - ordinary
    dev_new = {o.kind.label for d in dev for o in d.objects} - ordinary
    assert dev_new and eval_new and not dev_new & eval_new
    street_ev = [d for d in ev if not isinstance(d, CtxDrive)]
    street_dev = [d for d in dev if not isinstance(d, CtxDrive)]
    assert not {o.kind.long for d in street_dev for o in d.objects if o.anomaly} & {
        o.kind.long for d in street_ev for o in d.objects if o.anomaly
    }
    assert {d.seed for d in dev}.isdisjoint({d.seed for d in drives()})
    eval_things = {e.distractor.noun for e in episodes() if e.distractor}
    dev_eps = dev_episodes()
    dev_things = {e.distractor.noun for e in dev_eps if e.distractor}
    assert len(dev_things) == 12 and not dev_things & eval_things
    assert {e.scenario for e in dev_eps} == {"semantic_distractor", "neutral_distractor"}


def test_dev_and_eval_contextual_logs_share_no_seed_and_no_distractor() -> None:
    from logscan_evalgen.dev import dev_drives, dev_episodes

    ev = [d for d in drives() if isinstance(d, CtxDrive) and d.split == "eval"]
    dev = [d for d in dev_drives() if isinstance(d, CtxDrive)]
    assert len(ev) == 9 and len(dev) == 14
    assert {d.seed for d in ev}.isdisjoint({d.seed for d in dev})
    assert sum(bool(d.anomaly_spans) for d in dev) >= 8
    # every contextual kind eval holds is on dev too, so fusion is chosen on each of them
    assert {Path(d.name).name for d in ev} <= {Path(d.name).name for d in dev}
    kinds = ("hn_officer_red", "hn_cone_truck", "hn_waiting_person")
    assert all(any(d.name.endswith(k) for d in dev) for k in kinds)
    ev_eps = [e for e in episodes() if e.family == "contextual" and e.split == "eval"]
    dev_eps = [e for e in dev_episodes() if e.family == "contextual"]
    assert len(ev_eps) == 4 and len(dev_eps) == 4
    assert all(e.labels_only for e in (*ev_eps, *dev_eps))
    assert {e.seed for e in ev_eps}.isdisjoint({e.seed for e in dev_eps})
    assert {e.distractor.noun for e in ev_eps if e.distractor} == {
        "mug", "teacup", "stapler", "scissors"
    }  # fmt: skip
    assert not {e.distractor.noun for e in dev_eps if e.distractor} & {
        e.distractor.noun for e in episodes() if e.distractor
    }


def test_each_corpus_version_reads_its_drives_in_new_settings_and_seeds() -> None:
    """A split that has been read cannot judge rules written after reading it: a new
    version's evaluated drive takes a new seed, and a style, convention and track-id
    setting no earlier version read that drive in."""
    from logscan_evalgen.ctxdrives import EVAL_V31, EVAL_VERSION, FRESH, fresh

    versions = {"v3.1": list(EVAL_V31)} | {v: fresh(EVAL_V31, *a) for v, a in FRESH.items()}
    assert list(versions)[-1] == EVAL_VERSION
    for name, *_ in EVAL_V31:
        rows = [next(r for r in logs if r[0] == name) for logs in versions.values()]
        settings = [(r[1], r[2], r[4]) for r in rows]
        assert len(set(settings)) == len(rows), (name, settings)
        assert len({r[3] for r in rows}) == len(rows)
    ev = [d for d in drives() if isinstance(d, CtxDrive) and d.split == "eval"]
    assert {d.seed for d in ev} == {r[3] for r in versions[EVAL_VERSION]}


#: sha256 of logs written before the contextual family was added (they must not change).
OLD_LOGS = {
    "fit/drive/street_01": "a369ce0e8cc79f4487f737799c8c15c751e7bd2fabc8001a5ec04e67e19802e4",
    "fit/drive/street_02": "e3660aa64ae5eb2760001cfa422cbb1a87552c2c12e1b82e1d7aba902f4f5676",
    "eval/manip/semantic_01": "029cd09a8f43b9b9edcc7010b50d2c33a7f16bd9939bffe6598786354ede6197",
}


def test_the_street_logs_are_the_same_bytes_as_before(tmp_path: Path) -> None:
    """The numbers reported for the street drives and episodes must reproduce."""
    ds = {d.name: (i, d) for i, d in enumerate(drives())}
    es = {e.name: (i, e) for i, e in enumerate(episodes())}
    for name, digest in OLD_LOGS.items():
        if name in ds:
            rel, _ = write_drive(ds[name][1], tmp_path, ds[name][0])
        else:
            rel, _ = write_episode(es[name][1], tmp_path, es[name][0])
        assert hashlib.sha256((tmp_path / rel).read_bytes()).hexdigest() == digest, name


def _kinds(o: object) -> tuple:  # type: ignore[type-arg]
    return o.kinds if isinstance(o, Actor) else (o.kind,)  # type: ignore[attr-defined]
