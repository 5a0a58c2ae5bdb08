"""The sampling grid: which of a topic's message times a fixed-rate sample chooses.

The grid is anchored at the topic's first message: grid time ``g_k = t0 + k*P``
owns the half-open window ``[g_k - P/2, g_k + P/2)``; the message nearest to
``g_k`` in that window is chosen (the earlier one on a tie). Windows are
disjoint, so no message is chosen twice, and an empty window stays empty:
nothing is invented across a gap in the stream. Pure integer arithmetic on
numpy arrays (no reader, no image decoder: ``logscan info`` plans with it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def period_ns(rate_hz: float) -> int:
    """The grid period in integer nanoseconds."""
    if not rate_hz > 0:
        raise ValueError(f"sampling rate must be positive, got {rate_hz!r}")
    return min(max(1, round(1e9 / rate_hz)), 1 << 63)


def as_times(times: Sequence[int] | np.ndarray) -> np.ndarray:
    """Integer nanoseconds as ``int64``, or ``uint64`` where a time is 2**63 or more."""
    t = np.asarray(times)
    if t.dtype.kind in "iu" and t.dtype.itemsize <= 8:
        return t if t.dtype in (np.int64, np.uint64) else t.astype(np.int64)
    if t.size == 0:
        return np.empty(0, dtype=np.int64)
    try:
        return np.asarray(times, dtype=np.int64)
    except OverflowError:
        try:
            return np.asarray(times, dtype=np.uint64)
        except OverflowError:
            raise ValueError("times outside the 64-bit range") from None


def _offsets(ts: np.ndarray, t0: int) -> np.ndarray:
    """``ts - t0`` as ``uint64`` without overflow (``ts >= t0``, any 64-bit range)."""
    if ts.dtype == np.uint64:
        return ts - np.uint64(t0)
    # int64: flip the sign bit to map order-preservingly onto uint64, then subtract
    flip = np.uint64(1 << 63)
    return (ts.view(np.uint64) ^ flip) - (np.array([t0], dtype=np.int64).view(np.uint64) ^ flip)


def _slot_dist(ts: np.ndarray, t0: int, period: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid slot of each (sorted, >= ``t0``) time and its distance to the slot's grid time.

    Slot ``k`` owns ``[t0 + k*P - P/2, t0 + k*P + P/2)``; computed on unsigned offsets
    so that times anywhere in the 64-bit range neither overflow nor wrap.
    """
    rel = _offsets(ts, t0)
    p = np.uint64(period)
    q, r = rel // p, rel % p
    up = r >= np.uint64(period - period // 2)
    slot = q + up.astype(np.uint64)
    dist = np.where(up, p - r, r)
    return slot, dist


def slots(times: np.ndarray, t0: int, period: int) -> np.ndarray:
    return _slot_dist(times, t0, period)[0]


def select_sample_indices(times: Sequence[int] | np.ndarray, rate_hz: float = 2.0) -> np.ndarray:
    """Indices into ``times`` of the messages a ``rate_hz`` grid chooses, in time order.

    ``times`` need not be sorted (header stamps may not be); ties keep input order.
    Any 64-bit times work, signed or unsigned, up to the ends of the range.
    """
    t = as_times(times)
    if t.size == 0:
        return np.empty(0, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    period = period_ns(rate_hz)
    slot, dist = _slot_dist(ts, int(ts[0]), period)
    # within each slot pick the smallest distance, earliest position on ties
    key = np.lexsort((np.arange(ts.size), dist, slot))
    first = np.ones(ts.size, dtype=bool)
    first[1:] = slot[key][1:] != slot[key][:-1]
    chosen = np.sort(key[first])
    return order[chosen]


def gap_counts(slots: np.ndarray) -> tuple[int, int]:
    """Empty grid slots between used ones, and how many runs of them (gaps) there are."""
    if slots.size < 2:
        return 0, 0
    used = np.sort(slots)  # not np.unique: it imports numpy.ma, a cost for a short command
    used = used[np.concatenate(([True], used[1:] != used[:-1]))]
    jumps = np.diff(used) - np.uint64(1)
    return int(jumps.sum()), int((jumps > 0).sum())


__all__ = ["as_times", "gap_counts", "period_ns", "select_sample_indices", "slots"]
