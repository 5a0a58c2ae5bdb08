"""Fusion modes and interval building on hand-computed cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from logscan.errors import ConfigError
from logscan.intervals import build_intervals, effective_scores, fuse, ratio
from logscan.records import DetectorScore, FrameResult, ObjectVerdict, Verdict

T0 = 1_000_000_000_000
STEP = 500_000_000


def _results(
    pattern: str,
    *,
    log: str = "a.mcap",
    topic: str = "/cam",
    scores: list[float] | None = None,
) -> list[FrameResult]:
    """One frame per character: ``x`` flagged, ``.`` not; knn score from ``scores`` (default 2/0.5)."""
    out = []
    for i, c in enumerate(pattern):
        s = scores[i] if scores else (2.0 if c == "x" else 0.5)
        out.append(
            FrameResult(
                log,
                topic,
                T0 + i * STEP,
                f"d{i}",
                None,
                (DetectorScore("knn", s, 1.0, c == "x"),),
                fused_flag=c == "x",
            )
        )
    return out


def _spans(pattern: str, **kw: int) -> list[tuple[int, int, int]]:
    """(first index, last index, n_frames) of each interval."""
    _, ivs = build_intervals(_results(pattern), **kw)
    return [((i.start_ns - T0) // STEP, (i.end_ns - T0) // STEP, i.n_frames) for i in ivs]


def test_fuse_any_ors_flags() -> None:
    out = fuse({"a": np.array([1, 0, 0], bool), "b": np.array([0, 0, 1], bool)})
    assert out.tolist() == [True, False, True]
    assert out.dtype == bool


def test_fuse_k_of_n_counts_votes() -> None:
    flags = {
        "a": np.array([1, 1, 0, 1], bool),
        "b": np.array([1, 0, 0, 1], bool),
        "c": np.array([0, 1, 1, 1], bool),
    }
    assert fuse(flags, mode="k_of_n", k=2).tolist() == [True, True, False, True]
    assert fuse(flags, mode="k_of_n", k=3).tolist() == [False, False, False, True]


def test_fuse_k_of_n_rejects_k_above_n() -> None:
    with pytest.raises(ConfigError, match="k=3 exceeds"):
        fuse({"a": np.zeros(2, bool), "b": np.zeros(2, bool)}, mode="k_of_n", k=3)


def test_fuse_weighted_uses_weights_on_flags() -> None:
    flags = {"a": np.array([1, 0, 1], bool), "b": np.array([0, 1, 1], bool)}
    # a alone carries 3/4 of the weight: a-only passes 0.5, b-only (1/4) does not.
    assert fuse(flags, mode="weighted", weights={"a": 3.0}).tolist() == [True, False, True]
    assert fuse(flags, mode="weighted", weights={"a": 3.0}, weighted_threshold=0.8).tolist() == [
        False,
        False,
        True,
    ]


def test_fuse_weighted_soft_votes_from_ratios() -> None:
    flags = {"a": np.array([0, 0, 1], bool), "b": np.array([0, 0, 0], bool)}
    ratios = {"a": np.array([1.6, 0.2, np.nan]), "b": np.array([0.6, 1.0, 0.8])}
    # frame 0: (0.8 + 0.3)/2 = 0.55 -> flagged; frame 1: (0.1 + 0.5)/2 = 0.3;
    # frame 2: a not run (NaN) so only b counts: 0.4.
    out = fuse(flags, ratios, mode="weighted")
    assert out.tolist() == [True, False, False]


def test_fuse_weighted_single_detector_reproduces_its_flag() -> None:
    r = np.array([0.5, 0.99, 1.0, 3.0])
    out = fuse({"a": r >= 1.0}, {"a": r}, mode="weighted")
    assert out.tolist() == (r >= 1.0).tolist()


def test_fuse_rejects_mismatched_lengths_and_bad_settings() -> None:
    with pytest.raises(ConfigError, match="'b' have 3 frames, expected 2"):
        fuse({"a": np.zeros(2, bool), "b": np.zeros(3, bool)})
    with pytest.raises(ConfigError, match="unknown mode 'most'"):
        fuse({"a": np.zeros(2, bool)}, mode="most")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown detectors"):
        fuse({"a": np.zeros(2, bool)}, mode="weighted", weights={"z": 1.0})
    with pytest.raises(ConfigError, match="no detector flags"):
        fuse({})


def test_build_intervals_merges_gaps_up_to_max_gap() -> None:
    assert _spans("..xx.x..x", max_gap_frames=1) == [(2, 5, 4), (8, 8, 1)]
    assert _spans("..xx.x..x", max_gap_frames=2) == [(2, 8, 7)]
    assert _spans("..xx.x..x", max_gap_frames=0) == [(2, 3, 2), (5, 5, 1), (8, 8, 1)]


def test_build_intervals_drops_short_runs() -> None:
    assert _spans("x..xxx.x", max_gap_frames=0, min_frames=2) == [(3, 5, 3)]
    assert _spans("x..xxx.x", max_gap_frames=1, min_frames=5) == [(3, 7, 5)]


def test_build_intervals_single_frame_and_none() -> None:
    assert _spans("x", max_gap_frames=1) == [(0, 0, 1)]
    assert _spans("....") == []
    assert build_intervals([]) == ([], [])


def test_build_intervals_sets_ids_in_input_order() -> None:
    rows = _results(".xx..x")
    shuffled = [rows[i] for i in (5, 0, 3, 1, 4, 2)]
    out, ivs = build_intervals(shuffled, max_gap_frames=0, first_id=7)
    assert [r.t_ns for r in out] == [r.t_ns for r in shuffled]
    assert [r.interval_id for r in out] == [8, None, None, 7, None, 7]
    assert [i.id for i in ivs] == [7, 8]


def test_build_intervals_bridged_frames_belong_to_interval() -> None:
    out, ivs = build_intervals(_results("x.x"), max_gap_frames=1)
    assert [r.interval_id for r in out] == [0, 0, 0]
    assert ivs[0].n_frames == 3


def test_build_intervals_clears_stale_ids() -> None:
    rows = [r.__class__(**{**{f: getattr(r, f) for f in r.__dataclass_fields__}, "interval_id": 99}) for r in _results("x..")]  # fmt: skip
    out, _ = build_intervals(rows, max_gap_frames=0)
    assert [r.interval_id for r in out] == [0, None, None]


def test_build_intervals_groups_by_log_and_topic() -> None:
    rows = (
        _results(".x", log="b.bag", topic="/cam")
        + _results("x.", log="a.mcap", topic="/cam2")
        + _results("x.", log="a.mcap", topic="/cam1")
    )
    out, ivs = build_intervals(rows, max_gap_frames=5)
    assert [(i.id, i.log, i.topic) for i in ivs] == [
        (0, "a.mcap", "/cam1"),
        (1, "a.mcap", "/cam2"),
        (2, "b.bag", "/cam"),
    ]
    # the same timestamps in different groups never merge
    assert all(i.n_frames == 1 for i in ivs)
    assert [r.interval_id for r in out] == [None, 2, 1, None, 0, None]


def test_build_intervals_peak_detectors_and_reasons() -> None:
    def verdict(reason: str, anomaly: bool) -> Verdict:
        return Verdict(
            "anomaly" if anomaly else "normal",
            0.9 if anomaly else 0.2,
            (ObjectVerdict("sign", reason, anomaly), ObjectVerdict("car", "fine", False)),
        )

    frames = [
        FrameResult("a", "/c", T0, "d0", None,
                    (DetectorScore("knn", 3.0, 2.0, True), DetectorScore("gmm", 9.0, 10.0, False)),
                    verdict("odd", True), fused_flag=True),
        FrameResult("a", "/c", T0 + STEP, "d1", None,
                    (DetectorScore("knn", 5.0, 2.0, True), DetectorScore("gmm", 30.0, 10.0, True)),
                    verdict("odd", True), fused_flag=True),
        FrameResult("a", "/c", T0 + 2 * STEP, "d2", None,
                    (DetectorScore("knn", 1.0, 2.0, False),), verdict("very odd", True), fused_flag=True),
    ]  # fmt: skip
    _, (iv,) = build_intervals(frames)
    assert iv.detectors == ("gmm", "knn", "llm")
    # ratios: frame 0 knn 1.5, llm 1.8; frame 1 gmm 3.0; frame 2 only llm fired: 1.8
    assert iv.peak_t_ns == T0 + STEP
    assert iv.peak_score == pytest.approx(3.0)
    assert [r.text for r in iv.reasons] == ["sign: odd", "sign: very odd"]
    assert {r.detector for r in iv.reasons} == {"llm"}
    assert iv.duration_s == pytest.approx(1.0)


def test_build_intervals_keeps_every_distinct_reason_once() -> None:
    frames = [
        FrameResult("a", "/c", T0 + i * STEP, f"d{i}", None, (DetectorScore("k", 2, 1, True),),
                    Verdict("anomaly", 1.0, (ObjectVerdict(f"o{i}", "r", True),)), fused_flag=True)
        for i in [*range(15), 0]
    ]  # fmt: skip
    frames[-1] = replace(frames[-1], t_ns=T0 + 15 * STEP)
    _, (iv,) = build_intervals(frames)
    assert [r.text for r in iv.reasons] == [f"o{i}: r" for i in range(15)]


def test_build_intervals_rejects_bad_settings() -> None:
    with pytest.raises(ConfigError, match="max_gap_frames"):
        build_intervals([], max_gap_frames=-1)
    with pytest.raises(ConfigError, match="min_frames"):
        build_intervals([], min_frames=0)


def test_ratio_handles_nonpositive_thresholds() -> None:
    assert ratio(3.0, 2.0) == 1.5
    assert ratio(-5.0, -5.0) == 1.0
    assert ratio(-3.0, -5.0) == 3.0


def test_effective_scores_adds_llm_once() -> None:
    v = Verdict("anomaly", None)
    r = FrameResult("a", "/c", 0, "d", None, (DetectorScore("knn", 1, 2, False),), v)
    extra = effective_scores(r)[-1]
    assert extra.detector == "llm" and extra.flag and math.isnan(extra.score)
    own = FrameResult("a", "/c", 0, "d", None, (DetectorScore("llm", 0.4, 0.3, True),), v)
    assert effective_scores(own) == own.scores


# -- observers: a frame no fused detector saw is unobserved, never normal -----------------
def test_fuse_observed_is_none_where_no_detector_observed() -> None:
    from logscan.intervals import fuse_observed

    flags = {"a": np.array([1, 0, 0, 1], bool), "b": np.array([0, 0, 1, 1], bool)}
    seen = {"a": np.array([1, 1, 0, 0], bool), "b": np.array([0, 1, 0, 1], bool)}
    # frame 2: b "flags" but did not observe it -> nobody observed it -> None, not a flag
    assert fuse_observed(flags, seen) == [True, False, None, True]


def test_fuse_observed_unobserved_votes_leave_k_of_n_and_weighted_alone() -> None:
    from logscan.intervals import fuse_observed

    flags = {"a": np.array([1, 1], bool), "b": np.array([1, 0], bool)}
    seen = {"a": np.array([1, 1], bool), "b": np.array([0, 1], bool)}
    assert fuse_observed(flags, seen, mode="k_of_n", k=2) == [False, False]
    ratios = {"a": np.array([1.6, 1.6]), "b": np.array([5.0, 0.0])}
    # weighted: frame 0 is a's soft vote alone (0.8); frame 1 averages 0.8 and 0 -> 0.4
    out = fuse_observed(flags, seen, ratios, mode="weighted", weighted_threshold=0.5)
    assert out == [True, False]


def _verdict(label: str, score: float | None) -> Verdict:
    return Verdict(label, score)  # type: ignore[arg-type]


def test_fuse_frames_never_counts_an_undetermined_or_unasked_llm_as_normal() -> None:
    from logscan.intervals import fuse_frames

    nan = float("nan")
    scores = [{"emb": nan}, {"emb": nan}, {"emb": 0.1}, {"emb": nan}]
    verdicts = [None, _verdict("undetermined", None), None, _verdict("normal", 0.1)]
    per_frame, fused = fuse_frames(
        scores, [False] * 4, verdicts, {"emb": 1.0}, fused=["emb", "llm"]
    )
    assert fused == [None, None, False, False]
    assert [len(p) for p in per_frame] == [0, 0, 1, 0]  # NaN scores are not stored


def test_fuse_frames_lets_image_detectors_judge_frames_without_perception() -> None:
    from logscan.intervals import fuse_frames

    nan = float("nan")
    scores = [{"emb": nan, "maha": 3.0}, {"emb": nan, "maha": 0.2}, {"emb": nan, "maha": 3.0}]
    no_source = [True, True, False]
    _, fused = fuse_frames(
        scores, no_source, [None] * 3, {"emb": 1.0, "maha": 1.0},
        fused=["emb", "llm"], image_detectors=["maha"], weights={"llm": 2.0},
    )  # fmt: skip
    # frames 0/1 have no perception: maha judges them; frame 2 is unmatched: unobserved
    assert fused == [True, False, None]
    with pytest.raises(ConfigError, match="unknown"):
        fuse_frames(
            scores, no_source, [None] * 3, {"emb": 1.0, "maha": 1.0},
            fused=["emb"], image_detectors=["maha"], mode="weighted", weights={"embx": 1.0},
        )  # fmt: skip


def test_build_intervals_never_starts_an_interval_on_unobserved_frames() -> None:
    rs = _results("x..x")
    rs = [rs[0], replace_flag(rs[1], None), replace_flag(rs[2], None), rs[3]]
    _, ivs = build_intervals(rs, max_gap_frames=0)
    assert len(ivs) == 2
    only = [replace_flag(r, None) for r in _results("..")]
    assert build_intervals(only)[1] == []


def replace_flag(r: FrameResult, flag: bool | None) -> FrameResult:
    import dataclasses

    return dataclasses.replace(r, fused_flag=flag)
