"""The owlvit describer without weights: vocabulary, boxes -> description, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from logscan.describe import (
    DescribeContext,
    OwlViTDescriber,
    build_vocabulary,
    detections_to_description,
)
from logscan.describe.owlvit import default_vocabulary, query_texts
from logscan.errors import DescribeError
from logscan.records import Frame, LogInfo


def test_build_vocabulary_pairs_objects_with_predicates_in_order() -> None:
    vocab = build_vocabulary(["stop sign", " car ", "stop sign"], ["on a billboard", "on the road"])
    assert vocab == [
        ("stop sign", ""),
        ("stop sign", "on a billboard"),
        ("stop sign", "on the road"),
        ("car", ""),
        ("car", "on a billboard"),
        ("car", "on the road"),
    ]
    assert query_texts(vocab)[1] == "a photo of a stop sign on a billboard"
    with pytest.raises(DescribeError, match="vocabulary is empty"):
        build_vocabulary([], ["x"])


def test_default_vocabulary_ships_paper_style_predicates() -> None:
    objects, predicates = default_vocabulary()
    assert "stop sign" in objects and "on a billboard" in predicates


def test_detections_to_description_thresholds_suppresses_and_orders() -> None:
    vocab = build_vocabulary(["stop sign", "car"], ["on a billboard"])
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [50, 50, 60, 60], [80, 80, 90, 90]], float)
    scores = np.array([0.4, 0.9, 0.3, 0.05])
    labels = np.array([0, 1, 2, 3])  # stop sign, stop sign on a billboard, car, car on a billboard
    desc = detections_to_description(boxes, scores, labels, vocab, threshold=0.1, t_ns=7)
    # the 0.4 box overlaps the stronger 0.9 box (IoU 0.81) and is suppressed; 0.05 is below threshold
    assert desc.lines == ("stop sign on a billboard", "car")
    assert desc.objects[0].box == (1.0, 1.0, 10.0, 10.0)
    assert desc.objects[0].score == pytest.approx(0.9)
    assert desc.t_ns == 7 and desc.source == "owlvit"
    empty = detections_to_description(boxes, scores * 0, labels, vocab)
    assert empty.objects == ()
    with pytest.raises(DescribeError, match="outside the vocabulary"):
        detections_to_description(boxes[:1], scores[:1], np.array([99]), vocab)


def test_owlvit_without_weights_names_the_option(tmp_path) -> None:
    frames = [Frame("a.mcap", "/cam", 0, np.zeros((8, 8, 3), np.uint8), "d")]
    ctx = DescribeContext(LogInfo("a.mcap", "mcap-ros2", 0, 1, ()))
    with pytest.raises(DescribeError, match="needs option 'weights'"):
        OwlViTDescriber().describe(frames, ctx)
    with pytest.raises(DescribeError, match=r"no config.json; option 'weights'"):
        OwlViTDescriber(weights=tmp_path).describe(frames, ctx)
    assert OwlViTDescriber().describe([], ctx) == []


def test_owlvit_fingerprint_changes_with_vocabulary() -> None:
    a = OwlViTDescriber(weights="/w", objects=["car"])
    b = OwlViTDescriber(weights="/w", objects=["bus"])
    assert a.fingerprint != b.fingerprint
    assert a.fingerprint == OwlViTDescriber(weights="/w", objects=["car"]).fingerprint
