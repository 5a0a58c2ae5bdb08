"""The rate grid's gap counting."""

from __future__ import annotations

import numpy as np

from logscan.logs.grid import gap_counts


def test_gap_counts_on_unsorted_repeated_slots() -> None:
    slots = np.array([9, 3, 3, 4, 12, 9, 4, 5], dtype=np.uint64)  # used: 3 4 5 9 12
    assert gap_counts(slots) == (5, 2)  # 6 7 8 and 10 11 are empty: 5 slots in 2 gaps
    assert gap_counts(np.array([7, 7, 7], dtype=np.uint64)) == (0, 0)
    assert gap_counts(np.array([2], dtype=np.uint64)) == (0, 0)
