"""The fast text-embedding detector on real MiniLM embeddings of synthetic descriptions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from logscan.detectors import EmbeddingDetector
from logscan.detectors.embedding import object_text, shared_encoder, task_targets
from logscan.errors import DetectorError
from logscan.records import SceneDescription, SceneObject

# Test vocabulary only: the detector itself knows none of these words.
NOMINAL_OBJECTS = [
    ("car", "parked at the curb"), ("car", "driving ahead"), ("truck", "in the next lane"),
    ("pedestrian", "on the sidewalk"), ("stop sign", "at the intersection"),
    ("traffic light", "showing red"), ("traffic light", "showing green"), ("cyclist", "in the bike lane"),
    ("bus", "at the bus stop"), ("tree", "beside the road"),
]  # fmt: skip
ODD_OBJECTS = [
    ("stop sign", "painted on a billboard"), ("elephant", "walking on the road"),
    ("traffic light", "lying on a truck bed"), ("sailboat", "in the middle of the street"),
    ("piano", "on the crosswalk"), ("airplane", "parked on the highway"),
]  # fmt: skip


def _scene(rng: np.random.Generator, odd: bool) -> SceneDescription:
    idx = rng.choice(len(NOMINAL_OBJECTS), size=int(rng.integers(2, 5)), replace=False)
    objs = [SceneObject(*NOMINAL_OBJECTS[i]) for i in idx]
    if odd:
        objs.insert(
            int(rng.integers(0, len(objs))),
            SceneObject(*ODD_OBJECTS[int(rng.integers(len(ODD_OBJECTS)))]),
        )
    return SceneDescription(tuple(objs), "test")


def _scenes(n: int, seed: int, odd: bool = False) -> list[SceneDescription]:
    rng = np.random.default_rng(seed)
    return [_scene(rng, odd) for _ in range(n)]


@pytest.fixture(scope="module")
def driving() -> EmbeddingDetector:
    return EmbeddingDetector().fit(_scenes(150, 0))


def test_encoder_unit_vectors_and_memo() -> None:
    enc = shared_encoder()
    a = enc.encode(["a red car", "a red car", "an elephant"])
    assert a.shape == (3, 384) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(a[0], a[1])
    assert float(a[0] @ a[2]) < 0.9


def test_embedding_separates_unusual_objects(driving: EmbeddingDetector) -> None:
    nominal = driving.score_samples(_scenes(100, 1))
    odd = driving.score_samples(_scenes(60, 2, odd=True))
    assert nominal.dtype == np.float64
    auc = roc_auc_score(np.r_[np.zeros(len(nominal)), np.ones(len(odd))], np.r_[nominal, odd])
    assert auc > 0.9


@pytest.mark.parametrize("level", ["object", "scene", "both"])
def test_embedding_levels_score_unusual_higher(level: str) -> None:
    det = EmbeddingDetector(level=level).fit(_scenes(150, 0))
    assert (
        det.score_samples(_scenes(40, 2, odd=True)).mean()
        > det.score_samples(_scenes(40, 1)).mean()
    )


def test_embedding_threshold_false_positives_on_unseen_nominal() -> None:
    # Scene level: held-out nominal scenes are new combinations of known objects.
    det = EmbeddingDetector(level="scene").fit(_scenes(120, 0))
    fpr = (det.decision_function(_scenes(300, 3)) > 0).mean()
    assert 0.01 <= fpr <= 0.10


def test_embedding_save_load_identical(driving: EmbeddingDetector, tmp_path: Path) -> None:
    driving.save(tmp_path / "emb")
    back = EmbeddingDetector.load(tmp_path / "emb")
    probe = _scenes(30, 5, odd=True)
    np.testing.assert_array_equal(back.score_samples(probe), driving.score_samples(probe))
    assert back.offset_ == driving.offset_


def test_embedding_fit_is_deterministic() -> None:
    probe = _scenes(20, 5, odd=True)
    a = EmbeddingDetector().fit(_scenes(60, 0)).score_samples(probe)
    b = EmbeddingDetector().fit(_scenes(60, 0)).score_samples(probe)
    np.testing.assert_array_equal(a, b)


def test_embedding_empty_description_scores_zero(driving: EmbeddingDetector) -> None:
    assert driving.score_samples([SceneDescription((), "test")]).tolist() == [0.0]


def test_embedding_rejects_non_descriptions(driving: EmbeddingDetector) -> None:
    with pytest.raises(DetectorError, match="expected SceneDescription"):
        driving.score_samples(["a car"])
    with pytest.raises(DetectorError, match="not fitted"):
        EmbeddingDetector().score_samples(_scenes(1, 0))


# -- manipulation: resemblance to the task's targets --------------------------------------------
COLOURS = ["red", "green", "blue", "yellow", "purple", "white"]


def _manip(block: str, bowl: str, extra: SceneObject | None = None) -> SceneDescription:
    objs = [
        SceneObject(f"{block} block", attributes={"description": f"a small {block} cube"}),
        SceneObject(f"{bowl} bowl", attributes={"description": f"a round {bowl} bowl"}),
    ]
    if extra is not None:
        objs.append(extra)
    ctx = {
        "task": f"put the {block} blocks in a {bowl} bowl",
        "block_color": block,
        "bowl_color": bowl,
    }
    return SceneDescription(tuple(objs), "test", ctx)


def test_task_targets_from_context() -> None:
    assert task_targets({"block_color": "purple", "bowl_color": "green"}) == (
        "purple block",
        "green bowl",
    )
    assert task_targets({}) == ()
    assert (
        object_text(SceneObject("cup", attributes={"description": "a red cup"})) == "cup: a red cup"
    )


def test_embedding_flags_lookalike_not_unrelated_distractor() -> None:
    nominal = [_manip(b, w) for b in COLOURS for w in COLOURS if b != w]
    det = EmbeddingDetector().fit(nominal)
    assert det.offset_ == 0.0  # held-out nominal task scenes score exactly 0
    lookalike = SceneObject("toy brick", attributes={"description": "a small purple plastic cube"})
    unrelated = SceneObject(
        "sandal", attributes={"description": "a black leather sandal with straps"}
    )
    scores = det.score_samples(
        [
            _manip("purple", "green", lookalike),
            _manip("red", "yellow", unrelated),
            _manip("white", "blue"),
        ]
    )
    assert scores[2] == 0.0  # nominal task objects alone, even in an unseen pairing
    flags = det.decide(scores) > 0
    assert scores[0] > 0.0 and flags[0]
    assert not flags[1]
    # The same look-alike is harmless when the task is about other colours.
    assert det.score_samples([_manip("red", "yellow", lookalike)])[0] < scores[0]


def test_embedding_a_decoy_of_a_colour_no_nominal_task_named_is_no_lookalike() -> None:
    """The target contrast compares with the basic colour terms, not only the nominal ones:
    with four nominal colours, a white bowl beside a red-bowl task was "more like the red
    bowl than like any other (nominal) bowl"; a yellow look-alike stays one."""
    four = ["red", "green", "blue", "yellow"]
    nominal = [_manip(b, w) for b in four for w in four if b != w]
    lookalike = SceneObject("toy brick", attributes={"description": "a small yellow plastic cube"})
    probe = [_manip("yellow", "red", SceneObject(x)) for x in ("white bowl", "orange block")]
    probe.append(_manip("yellow", "red", lookalike))
    only_nominal = EmbeddingDetector(colour_terms=[]).fit(nominal).score_samples(probe)
    basic = EmbeddingDetector().fit(nominal).score_samples(probe)
    assert only_nominal[0] > 0 and only_nominal[1] > 0  # the old comparison: false alarms
    assert basic[0] == 0.0 and basic[1] == 0.0
    assert basic[2] > 0.1


def _alone(label: str, predicate: str = "", lane: str | None = None) -> SceneDescription:
    attrs = {"lane": lane} if lane else {}
    return SceneDescription((SceneObject(label, predicate, attributes=attrs),), "test")


def test_embedding_novelty_beside_the_road_is_weighed_down_unless_it_looks_like_a_sign(
    driving: EmbeddingDetector,
) -> None:
    piano = [_alone("piano", "on the crosswalk", lane) for lane in ("ego lane", None)]
    piano.append(_alone("piano", "on the crosswalk", "right of the road"))
    ego, unknown, beside = driving.score_samples(piano)
    assert ego > driving.offset_
    assert unknown == ego  # a place logscan does not know is never discounted
    # the lanes beside the ego lane are on the road too
    lanes = [_alone("piano", "on the crosswalk", lane) for lane in ("left lane", "right lane")]
    assert list(driving.score_samples(lanes)) == [ego, ego]
    assert beside == pytest.approx(driving.off_lane_weight * ego, abs=1e-4)
    # a sign beside the road matters wherever it stands (the reactive classes)
    sign = [
        _alone("stop sign", "painted on a billboard", lane)
        for lane in ("ego lane", "left of the road")
    ]
    s_ego, s_beside = driving.score_samples(sign)
    assert s_beside == pytest.approx(s_ego, abs=1e-4) and s_ego > 0
    # a name that only shares a word with a sign's is nearer an ordinary class: no weight
    barrel = [_alone("traffic barrel", "", lane) for lane in ("ego lane", "right of the road")]
    b_ego, b_beside = driving.score_samples(barrel)
    assert b_ego > 0 and b_beside == pytest.approx(driving.off_lane_weight * b_ego, abs=1e-4)
    assert "traffic cone" in driving.ordinary_classes_
    assert "stop sign" not in driving.ordinary_classes_
    reason = driving.explain([piano[2]])[0][0].text
    assert "weighed 0.3 off the ego lane" in reason and "piano" in reason
    # weight 1 switches it off
    flat = EmbeddingDetector(off_lane_weight=1.0).fit(_scenes(150, 0))
    assert flat.score_samples(piano[2:])[0] == pytest.approx(ego, abs=1e-4)


@pytest.mark.parametrize(
    "kw",
    [
        {"off_lane_weight": 1.5},
        {"off_lane_weight": True},
        {"off_lane_weight": "low"},
        {"reactive": "stop sign"},
        {"reactive": ["stop sign", ""]},
        {"colour_terms": "red"},
    ],
)
def test_embedding_rejects_bad_relevance_and_colour_options(kw: dict) -> None:
    with pytest.raises(DetectorError, match=next(iter(kw))):
        EmbeddingDetector(**kw)


# -- reasons --------------------------------------------------------------------------------------
def test_embedding_reason_names_the_odd_phrase_and_the_nearest_nominal_one(
    driving: EmbeddingDetector,
) -> None:
    nominal_texts = {object_text(SceneObject(*o)) for o in NOMINAL_OBJECTS}
    elephant = SceneObject("elephant", "walking on the road", box=(10.0, 20.0, 50.0, 80.0))
    probe = [SceneDescription((SceneObject(*NOMINAL_OBJECTS[0]), elephant), "test")]
    assert driving.decision_function(probe)[0] > 0
    (reasons,) = driving.explain(probe)
    top = reasons[0]
    assert top.detector == "embedding" and top.phrase == "elephant walking on the road"
    assert top.nearest in nominal_texts and top.box == (10.0, 20.0, 50.0, 80.0)
    assert top.score == driving.score_samples(probe)[0] and top.offset == driving.offset_
    assert top.text == (
        f'"elephant walking on the road" — {top.score:.3g} from nearest nominal '
        f'"{top.nearest}", threshold {driving.offset_:.3g}'
    )
    # The familiar car is no reason: only phrases above the threshold are named.
    assert all(r.phrase != "car parked at the curb" for r in reasons)


def test_embedding_reasons_for_every_flagged_scene_name_one_of_its_phrases(
    driving: EmbeddingDetector,
) -> None:
    probe = _scenes(30, 7, odd=True)
    flagged = np.flatnonzero(driving.decision_function(probe) > 0)
    assert flagged.size >= 20
    nominal_texts = {object_text(SceneObject(*o)) for o in NOMINAL_OBJECTS}
    for i, reasons in zip(flagged, driving.explain(probe, flagged), strict=True):
        phrases = {object_text(o) for o in probe[i].objects}
        assert reasons and all(r.phrase in phrases and r.nearest in nominal_texts for r in reasons)
        assert max(r.score for r in reasons) == driving.score_samples([probe[i]])[0]


def test_embedding_scene_level_reason_names_the_nearest_nominal_scene() -> None:
    det = EmbeddingDetector(level="both").fit(_scenes(80, 0))
    probe = _scenes(5, 2, odd=True)
    for reasons in det.explain(probe):
        scene = [r for r in reasons if r.text.startswith("scene ")]
        assert len(scene) == 1 and scene[0].nearest in det.scene_texts_
        assert "(added to the object distance)" in scene[0].text


def test_embedding_target_reason_names_the_target_it_resembles() -> None:
    nominal = [_manip(b, w) for b in COLOURS for w in COLOURS if b != w]
    det = EmbeddingDetector().fit(nominal)
    lookalike = SceneObject("toy brick", attributes={"description": "a small purple plastic cube"})
    probe = [_manip("purple", "green", lookalike), _manip("white", "blue")]
    scores = det.score_samples(probe)
    (flagged, calm) = det.explain(probe)
    r = flagged[0]
    assert r.phrase == "toy brick: a small purple plastic cube" and r.target == "purple block"
    assert r.score == scores[0] > det.offset_
    assert 'resembles the task target "purple block" by' in r.text
    assert r.nearest is not None and r.nearest in det.object_texts_
    # A scene of task objects alone says there was nothing unfamiliar.
    assert calm[0].score == 0.0 and "no object unlike the nominal ones" in calm[0].text


def test_embedding_reason_for_an_empty_scene_says_so(driving: EmbeddingDetector) -> None:
    (reasons,) = driving.explain([SceneDescription((), "test")])
    assert reasons[0].text.startswith("no objects: score 0")


def test_embedding_bundle_saved_before_the_relevance_keys_loads_with_the_old_behaviour(
    driving: EmbeddingDetector, tmp_path: Path
) -> None:
    """A detector saved without ``off_lane_weight`` / ``colour_terms`` was calibrated
    without them: it loads scoring as it did (weight 1, nominal colours only)."""
    import json

    driving.save(tmp_path / "det")
    meta_path = tmp_path / "det" / "detector.json"
    meta = json.loads(meta_path.read_text())
    for key in ("off_lane_weight", "colour_terms", "reactive"):
        del meta["config"][key]
    meta_path.write_text(json.dumps(meta))
    old = EmbeddingDetector.load(tmp_path / "det")
    assert old.off_lane_weight == 1.0 and old.colour_terms == []
    beside = _alone("piano", "on the crosswalk", "right of the road")
    ego = _alone("piano", "on the crosswalk", "ego lane")
    assert old.score_samples([beside])[0] == driving.score_samples([ego])[0]
    assert old.ordinary_classes_ == driving.ordinary_classes_  # the extra meta is kept
