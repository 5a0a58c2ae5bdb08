"""Causes: flagged intervals grouped by what flagged them (the real MiniLM encoder)."""

from __future__ import annotations

from itertools import count

import numpy as np
import pytest

from logscan.causes import (
    CauseInput,
    cause_input,
    causes_for,
    find_cause,
    group_causes,
    load_causes,
)
from logscan.records import Interval, Reason

T0 = 1_700_000_000_000_000_000
_ids = count()


def _iv(log: str, phrase: str | None, t: int, detector: str = "embedding") -> Interval:
    i = next(_ids)
    reasons = (
        (Reason("embedding", f'"{phrase}"', 0.2, 0.085, phrase=phrase, nearest="pole by the road"),)
        if phrase
        else (Reason(detector, "2.1x its threshold", 2.1, 1.0),)
    )
    return Interval(i, log, "/cam", T0 + t * 10**9, T0 + (t + 2) * 10**9, 5, (detector,),
                    T0 + t * 10**9, 2.0, reasons)  # fmt: skip


@pytest.fixture(scope="module")
def embed():  # type: ignore[no-untyped-def]
    from logscan.detectors.text import shared_encoder

    return shared_encoder().encode


def test_recurring_ordinary_signs_form_one_cause_across_logs_and_a_sign_on_a_van_stays_apart(
    embed,  # type: ignore[no-untyped-def]
) -> None:
    ivs = [
        _iv("drive_a.mcap", "speed limit 50 sign on the pole by the road", 10),
        _iv("drive_a.mcap", "speed limit 50 sign on the pole by the road, moving with it", 80),
        _iv("drive_b.mcap", "speed limit 50 sign on a pole beside the road", 30),
        _iv("drive_b.mcap", "stop sign on a van on the van on the road, moving with it", 50),
        _iv("drive_c.mcap", "stop sign on a van on the van on the road", 5),
        _iv("drive_c.mcap", "stop sign on the pole by the road", 60),
        _iv("drive_c.mcap", None, 90, detector="scod"),
    ]
    causes = group_causes([cause_input(iv) for iv in ivs], embed)
    sizes = [(c.size, c.phrase) for c in causes]
    assert sizes[0][0] == 3 and "speed limit 50 sign" in str(sizes[0][1])
    assert causes[0].logs == ("drive_a.mcap", "drive_b.mcap")  # grouped across logs
    van = next(c for c in causes if c.phrase and "van" in c.phrase)
    pole = next(c for c in causes if c.phrase == "stop sign on the pole by the road")
    assert van.size == 2 and pole.size == 1  # "stop sign" in both: not one cause
    assert not set(van.intervals) & set(pole.intervals)
    image = [c for c in causes if c.phrase is None]
    assert len(image) == 1 and image[0].detector == "scod" and image[0].size == 1
    assert [c.number for c in causes] == list(range(1, len(causes) + 1))
    assert find_cause(causes, 1) is causes[0] and find_cause(causes, causes[0].id) is causes[0]


def test_causes_are_reused_without_the_encoder_while_the_intervals_are_unchanged(
    embed,  # type: ignore[no-untyped-def]
) -> None:
    ivs = [_iv("a.mcap", "cow on the road in the ego lane", 1), _iv("b.mcap", "cow on the road, in the ego lane", 9)]  # fmt: skip
    calls: list[int] = []

    def encoder():  # type: ignore[no-untyped-def]
        calls.append(1)
        return embed

    first = causes_for(ivs, None, encoder)
    assert calls == [1] and len(first["causes"]) == 1
    again = causes_for(ivs, first, encoder)
    assert calls == [1] and again == first  # no encoder loaded
    changed = causes_for([*ivs, _iv("c.mcap", "sofa on the road", 3)], first, encoder)
    assert calls == [1, 1] and len(changed["causes"]) == 2
    assert [c.size for c in load_causes({"causes": changed})] == [2, 1]


def test_an_interval_without_reasons_is_a_cause_of_its_own() -> None:
    iv = Interval(0, "x.mcap", "/cam", T0, T0 + 1, 1, ("mahalanobis",), T0, 1.5, ())
    inp = cause_input(iv)
    assert inp == CauseInput(iv.key, 0, "x.mcap", "/cam", T0, T0 + 1, T0, 1.5, "mahalanobis", None, None)  # fmt: skip
    [cause] = group_causes([inp], embed=lambda texts: pytest.fail("no phrase to embed"))
    assert cause.size == 1 and cause.phrase is None


def test_image_only_intervals_group_by_their_peak_frames_features() -> None:
    rng = np.random.default_rng(0)
    scene_a, scene_b = rng.normal(size=64), rng.normal(size=64)
    ivs = [_iv(f"log_{k}.mcap", None, 10 * k, detector="scod") for k in range(5)]
    ivs.append(_iv("log_x.mcap", None, 70, detector="mahalanobis"))
    near = [scene_a + 0.02 * rng.normal(size=64) for _ in range(3)] + [scene_b, scene_b + 0.02 * rng.normal(size=64)]  # fmt: skip
    feats = {iv.key: (f, 0.01) for iv, f in zip(ivs, near, strict=False)}
    feats[ivs[5].key] = (scene_a, 0.01)  # another detector: never merged with scod's
    causes = group_causes([cause_input(iv) for iv in ivs], embed=lambda t: pytest.fail("no phrase"),
                          image_features=feats)  # fmt: skip
    assert sorted(c.size for c in causes) == [1, 2, 3]
    big = max(causes, key=lambda c: c.size)
    assert big.detector == "scod" and set(big.intervals) == {iv.key for iv in ivs[:3]}
    assert big.phrase is None and len(big.logs) == 3
    alone = group_causes([cause_input(iv) for iv in ivs], embed=lambda t: [], image_features={})
    assert [c.size for c in alone] == [1] * 6  # no frames to compare: every one single
