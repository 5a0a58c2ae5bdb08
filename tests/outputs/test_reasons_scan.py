"""Reasons through the scan: the detect stage explains what it flags, caches it, and the tables
and intervals carry it (issue 18).

Every detector of the registry is fitted in one bundle on small synthetic frames and
descriptions; the detect stage (the one the scan runs) scores odd frames through a real
cache, and each frame a detector flags must come back with that detector's reasons.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence

import numpy as np
import pytest

from logscan.cache import Cache
from logscan.detectors import DETECTORS, DetectorBundle, fit_bundle
from logscan.intervals import build_intervals, flag_reasons, union_reasons
from logscan.models import prepare_image
from logscan.outputs.tables import (
    intervals_frame,
    intervals_from_frame,
    results_frame,
    results_from_frame,
)
from logscan.pipeline.cached import cached_map
from logscan.pipeline.stages import DetectItem, DetectStage, threshold_of
from logscan.records import (
    DetectorScore,
    Frame,
    FrameResult,
    ObjectVerdict,
    Reason,
    SceneDescription,
    SceneObject,
    Verdict,
)

H, W = 64, 80
#: The detectors judged here: those that flag a frame for what it holds. The contextual
#: ones (a pair, a state, a colourless look-alike) need their own odd data and get it in
#: the registry contract (tests/detectors/test_detector_registry.py).
JUDGED = sorted(set(DETECTORS) - {"combination", "state", "resemblance"})
NOMINAL_PHRASES = ["car parked", "truck ahead", "pedestrian on the sidewalk", "stop sign"]
ODD_PHRASES = ["elephant on the road", "sailboat in the street", "piano on the crosswalk"]


def _road(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[: H // 2] = (120, 160, 220)
    img[H // 2 :] = (90, 90, 90)
    x = int(rng.integers(5, W - 20))
    img[H // 2 + 5 : H // 2 + 15, x : x + 14] = (200, 30, 30)
    noise = rng.integers(-8, 9, img.shape)
    return np.clip(img.astype(int) + noise, 0, 255).astype(np.uint8)


def _tiles(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    for y in range(0, H, 16):
        for x in range(0, W, 16):
            img[y : y + 16, x : x + 16] = rng.integers(0, 256, 3)
    return img


def _desc(rng: np.random.Generator, odd: bool) -> SceneDescription:
    words = list(rng.choice(NOMINAL_PHRASES, size=2, replace=False))
    if odd:
        words.append(str(rng.choice(ODD_PHRASES)))
    return SceneDescription(
        tuple(
            SceneObject(w, box=(2.0 + 10 * i, 3.0, 20.0 + 10 * i, 30.0))
            for i, w in enumerate(words)
        ),
        "test",
    )


def _frame(i: int, img: np.ndarray) -> Frame:
    return Frame("a.mcap", "/cam", 1_000 + i, img, hashlib.sha256(img.tobytes()).hexdigest())


@pytest.fixture(scope="module")
def bundle() -> DetectorBundle:
    rng = np.random.default_rng(0)
    images = np.stack([_road(rng) for _ in range(40)])
    descs = [_desc(rng, False) for _ in range(40)]
    return fit_bundle(
        JUDGED,
        images=images,
        descriptions=descs,
        config={
            "mahalanobis": {"image_size": 64, "n_components": 8},
            "scod": {"image_size": 64, "epochs": 20, "k": 5, "n_pca": 8},
            "autoencoder": {"size": 16, "epochs": 3},
        },
        groups=[f"log{i // 10}" for i in range(40)],
        image_groups=[f"log{i // 10}" for i in range(40)],
    )


@pytest.fixture(scope="module")
def odd_items() -> list[DetectItem]:
    rng = np.random.default_rng(1)
    return [DetectItem(_frame(i, _tiles(rng)), _desc(rng, True)) for i in range(6)]


def _stage(bundle: DetectorBundle, kind: str) -> DetectStage:
    return DetectStage(bundle, kind, bundle.names(kind))  # type: ignore[arg-type]


def _run(bundle: DetectorBundle, items: Sequence[DetectItem], cache: Cache) -> dict[str, list]:
    """Per detector, (score, reasons) of every item, as the scan's detect stage gives them."""
    out: dict[str, list] = {}
    for kind in ("image", "text"):
        stage = _stage(bundle, kind)
        got, _ = cached_map(stage, items, cache)
        for j, name in enumerate(stage.names):
            out[name] = [g[j] for g in got]
    return out


def test_every_detector_gives_a_non_empty_reason_for_each_frame_it_flags(
    bundle: DetectorBundle, odd_items: list[DetectItem]
) -> None:
    got = _run(bundle, odd_items, Cache(None))
    assert set(got) == set(JUDGED)
    for name, per_item in got.items():
        thr = threshold_of(bundle[name])
        flagged = [(s, rs) for s, rs in per_item if s > thr]
        assert flagged, f"{name}: flagged none of the odd frames"
        for _score, reasons in flagged:
            assert reasons and all(r.detector == name and r.text.strip() for r in reasons)
            assert max(r.score for r in reasons) > thr
        # below the threshold nothing is explained (no cost for the frames that pass)
        assert all(not rs for s, rs in per_item if not s > thr)


def test_embedding_reason_names_a_phrase_of_the_frame_and_of_the_nominal_set(
    bundle: DetectorBundle, odd_items: list[DetectItem]
) -> None:
    got = _run(bundle, odd_items, Cache(None))["embedding"]
    for item, (score, reasons) in zip(odd_items, got, strict=True):
        assert score > threshold_of(bundle["embedding"])
        phrases = {o.phrase for o in item.description.objects}
        top = reasons[0]
        assert top.phrase in phrases and top.phrase in ODD_PHRASES
        assert top.nearest in NOMINAL_PHRASES
        assert f'"{top.phrase}"' in top.text and f'"{top.nearest}"' in top.text
        # cached without a box (frames with the same objects elsewhere share the entry) ...
        assert all(r.box is None for r in reasons)
        # ... and given the one of the phrase in this frame's description when flagged
        box = next(o.box for o in item.description.objects if o.phrase == top.phrase)
        thr = threshold_of(bundle["embedding"])
        flagged = [DetectorScore("embedding", score, thr, True)]
        anchored = flag_reasons({"embedding": reasons}, flagged, None, item.description)
        assert anchored[0].phrase == top.phrase and anchored[0].box == box


def test_reasons_are_cached_with_the_scores_and_recomputed_for_a_changed_detector(
    bundle: DetectorBundle, odd_items: list[DetectItem], monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = Cache(None)
    cold = _run(bundle, odd_items, cache)

    def no_explain(*a: object, **k: object) -> None:
        raise AssertionError("a warm rescan must not explain again")

    with monkeypatch.context() as m:
        m.setattr(DetectorBundle, "explain", no_explain)
        m.setattr(DetectorBundle, "score_images", no_explain)
        warm = _run(bundle, odd_items, cache)
    for name in cold:
        assert [s for s, _ in warm[name]] == [s for s, _ in cold[name]]
        assert [rs for _, rs in warm[name]] == [rs for _, rs in cold[name]]

    def heat(run: dict[str, list]) -> list[bytes]:  # left out of Reason's equality
        return [
            r.heatmap.tobytes() for _, rs in run["autoencoder"] for r in rs if r.heatmap is not None
        ]

    assert heat(cold) and heat(warm) == heat(cold)  # the overlay survives the cache
    # a recalibrated detector (another threshold) is a new key: computed again
    stage = _stage(bundle, "text")
    before = stage.keys(odd_items[0])
    det = bundle["embedding"]
    old = det.offset_
    try:
        det.offset_ = old + 0.01
        assert stage.keys(odd_items[0]) != before
        _, count = cached_map(stage, odd_items, cache)
        assert count.computed == len(odd_items) and count.hits == 0
    finally:
        det.offset_ = old
    # so is a bundle fitted on other nominal data (another fingerprint)
    other = DetectorBundle(bundle.detectors, fingerprint="other", seed=0)
    assert _stage(other, "text").keys(odd_items[0]) != before


def _result(t: int, reasons: tuple[Reason, ...], flag: bool = True) -> FrameResult:
    return FrameResult(
        "a.mcap", "/cam", t, f"d{t}", None, (DetectorScore("embedding", 0.5, 0.1, flag),),
        fused_flag=flag, reasons=reasons,
    )  # fmt: skip


def test_an_intervals_reasons_are_the_union_of_its_frames_strongest_first() -> None:
    a = Reason("embedding", '"elephant" — 0.4', 0.4, 0.1, phrase="elephant")
    b = Reason("embedding", '"piano" — 0.9', 0.9, 0.1, phrase="piano")
    c = Reason("mahalanobis", "mahalanobis: 1.2x", 60.0, 50.0)
    frames = [_result(0, (a,)), _result(1, (a, c)), _result(2, (), flag=False), _result(3, (b,))]
    _, (iv,) = build_intervals(frames, max_gap_frames=1)
    assert set(iv.reasons) == {a, b, c} == {r for f in frames for r in f.reasons}
    assert iv.reasons == (b, a, c)  # ratios 9, 4, 1.2
    assert len(iv.reasons) == len(set(iv.reasons))
    assert union_reasons([[a], [a, c], [b]]) == iv.reasons


def test_a_frames_reasons_are_its_flagging_detectors_and_the_llms() -> None:
    desc = SceneDescription(
        (SceneObject("elephant", "on the road", box=(1.0, 2.0, 3.0, 4.0)), SceneObject("car")), "t"
    )
    emb = Reason("embedding", "far", 0.4, 0.1)
    knn = Reason("mahalanobis", "x", 60.0, 50.0)
    verdict = Verdict(
        "anomaly", 0.8,
        (ObjectVerdict("elephant on the road", "animals do not belong", True),
         ObjectVerdict("car", "fine", False)),
    )  # fmt: skip
    scores = [
        DetectorScore("embedding", 0.4, 0.1, True),
        DetectorScore("mahalanobis", 40, 50, False),
    ]
    got = flag_reasons({"embedding": (emb,), "mahalanobis": (knn,)}, scores, verdict, desc)
    assert [r.detector for r in got] == ["embedding", "llm"]  # mahalanobis did not flag
    llm = got[1]
    assert llm.text == "elephant on the road: animals do not belong"
    assert llm.box == (1.0, 2.0, 3.0, 4.0) and llm.phrase == "elephant on the road"
    assert flag_reasons({}, scores, dataclasses.replace(verdict, label="normal"), desc) == ()


def test_reasons_round_trip_through_the_results_and_intervals_tables() -> None:
    a = Reason("embedding", '"elephant" — 0.4 from nearest nominal "car"', 0.4, 0.1,
               phrase="elephant", nearest="car", box=(1.0, 2.0, 3.0, 4.0))  # fmt: skip
    c = Reason("autoencoder", "reconstruction error 2x", 0.02, 0.01, box=(0.0, 0.0, 8.0, 8.0))
    frames = [_result(0, (a,)), _result(1, (a, c)), _result(2, (), flag=False)]
    results, intervals = build_intervals(frames)
    df = results_frame(results)
    assert df["reasons"].iloc[2] == "[]" and '"nearest":"car"' in df["reasons"].iloc[0]
    assert [r.reasons for r in results_from_frame(df)] == [r.reasons for r in results]
    back = intervals_from_frame(intervals_frame(intervals))
    assert back[0].reasons == intervals[0].reasons == (a, c)
    # a results table from before reasons reads back with none
    assert all(r.reasons == () for r in results_from_frame(df.drop(columns="reasons")))


def test_reasons_that_read_the_same_count_once_in_an_interval() -> None:
    a0 = Reason("embedding", '"elephant" — 0.4', 0.4, 0.1, phrase="elephant", box=(1, 1, 5, 5))
    a1 = dataclasses.replace(a0, box=(2, 2, 6, 6))  # the same object a frame later
    _, (iv,) = build_intervals([_result(0, (a0,)), _result(1, (a1,))])
    assert iv.reasons == (a0,)


def test_the_scan_keeps_no_heat_map_and_boxes_in_the_frames_pixels(
    bundle: DetectorBundle, odd_items: list[DetectItem]
) -> None:
    rng = np.random.default_rng(3)
    wide = [DetectItem(_frame(100 + i, np.repeat(np.repeat(_tiles(rng), 16, 0), 16, 1)), it.description)
            for i, it in enumerate(odd_items[:2])]  # fmt: skip
    assert wide[0].frame.width == W * 16  # wider than the detectors' input: downscaled for them
    stage = _stage(bundle, "image")
    got, _ = cached_map(stage, wide, Cache(None))
    j = stage.names.index("autoencoder")
    explained = 0
    for item, per_det in zip(wide, got, strict=True):
        _score, reasons = per_det[j]
        if not reasons:
            continue
        explained += 1
        (r,) = reasons
        assert r.box is not None and r.heatmap is not None and r.heatmap.max() == 255
        small = prepare_image(item.frame.image)
        (raw,) = bundle.explain("autoencoder", [small])[0]
        k = item.frame.width / small.shape[1]
        assert k == 2 and r.box == pytest.approx(tuple(v * k for v in raw.box))
    assert explained, "the autoencoder flagged none of the wide odd frames"
