"""cached_map, the Stage protocol's one cache policy (``pipeline.cached``)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field

from logscan.cache import Cache
from logscan.pipeline.cached import cached_map


@dataclass
class Squares:
    """A toy stage: n -> n*n, stored under one key per item (two for ``pair``)."""

    namespace: str = "toy"
    pair: bool = False
    calls: list[list[int]] = field(default_factory=list)

    @property
    def fingerprint(self) -> str:
        return "sq-v1"

    def keys(self, item: int) -> tuple[str, ...] | None:
        if item < 0:
            return None
        return (f"{item}", f"{item}b") if self.pair else (f"{item}",)

    def compute(self, items: Sequence[int]) -> list[int]:
        self.calls.append(list(items))
        return [i * i for i in items]

    def encode(self, out: int) -> tuple[bytes, ...]:
        return tuple(json.dumps(out).encode() for _ in range(2 if self.pair else 1))

    def decode(self, values: Sequence[bytes]) -> int:
        return int(json.loads(values[0]))


def test_cached_map_computes_misses_once_and_reads_hits_back() -> None:
    cache, stage = Cache(None), Squares()
    out, count = cached_map(stage, [3, 1, 3], cache)
    assert out == [9, 1, 9] and count.computed == 3 and count.hits == 0
    out, count = cached_map(stage, [1, 2, 3], cache)
    assert out == [1, 4, 9] and stage.calls[-1] == [2]
    assert count.computed == 1 and count.hits == 2


def test_cached_map_counts_per_key_and_recomputes_a_partial_hit() -> None:
    cache, stage = Cache(None), Squares(pair=True)
    cached_map(stage, [5], cache)
    cache.clear("toy")
    cache.put("toy", "5", b"25")  # one of the item's two keys only
    out, count = cached_map(stage, [5], cache)
    assert out == [25] and stage.calls[-1] == [5]
    assert count.computed == 2 and count.hits == 0


def test_cached_map_never_caches_items_without_keys() -> None:
    cache, stage = Cache(None), Squares()
    for _ in range(2):
        out, count = cached_map(stage, [-2, 4], cache)
    assert out == [4, 16] and stage.calls[-1] == [-2]
    assert count.computed == 1 and count.hits == 1
    assert {s.namespace: s.entries for s in cache.stats()} == {"toy": 1}


def test_cached_map_of_nothing_computes_nothing() -> None:
    stage = Squares()
    assert cached_map(stage, [], Cache(None))[0] == [] and stage.calls == []
