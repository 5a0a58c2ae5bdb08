"""What detectors take in: image batches validated, rows of any input taken (``detectors.inputs``)."""

from __future__ import annotations

import numpy as np
import pytest

from logscan.detectors.inputs import as_images, take
from logscan.errors import DetectorError


def test_one_frame_or_a_batch_becomes_a_list_of_frames() -> None:
    one = np.zeros((4, 6, 3), np.uint8)
    assert len(as_images(one, "ae")) == 1
    assert len(as_images(np.zeros((2, 4, 6, 3), np.uint8), "ae")) == 2
    assert len(as_images([one, one], "ae")) == 2


@pytest.mark.parametrize(
    "bad",
    [np.zeros((4, 6, 3), np.float32), np.zeros((4, 6, 4), np.uint8), np.zeros((4, 6), np.uint8)],
    ids=["float", "four-channel", "grey"],
)
def test_a_frame_that_is_not_uint8_rgb_is_refused_naming_the_detector_and_frame(
    bad: np.ndarray,
) -> None:
    ok = np.zeros((4, 6, 3), np.uint8)
    with pytest.raises(DetectorError, match=r"detector 'ae': frame 1 is not uint8 RGB"):
        as_images([ok, bad], "ae")


def test_take_selects_rows_of_arrays_lists_and_take_capable_inputs() -> None:
    idx = np.array([2, 0])
    assert take(np.arange(4) * 10, idx).tolist() == [20, 0]
    assert take(["a", "b", "c"], idx) == ["c", "a"]

    class Features:
        def take(self, i: np.ndarray) -> str:
            return f"rows {i.tolist()}"

    assert take(Features(), idx) == "rows [2, 0]"
