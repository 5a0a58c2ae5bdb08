"""The scan's one cache policy: a :class:`Stage` maps a batch of items to outputs through
the shared cache (:func:`cached_map`), the only place a stage's cache is read or written.

A stage names its cache namespace, a fingerprint of what computes (describer, detector
bundle, monitor), the content keys an item's output is stored under, and ``compute``; an
item whose keys all hit is decoded, the rest are computed in one call and stored. The
scan's stages are in :mod:`logscan.pipeline.stages`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

from logscan.cache import Cache

In = TypeVar("In", contravariant=True)
Out = TypeVar("Out")


class Stage(Protocol[In, Out]):
    """One step of the scan over a batch of items."""

    #: The cache namespace its outputs are stored in.
    namespace: str

    @property
    def fingerprint(self) -> str:
        """What computes the outputs (model, settings): part of every content key."""
        ...

    def keys(self, item: In) -> tuple[str, ...] | None:
        """The content keys ``item``'s output is stored under; ``None``: never cached here."""
        ...

    def compute(self, items: Sequence[In]) -> list[Out]:
        """The outputs of ``items``, one each, in order."""
        ...

    def encode(self, out: Out) -> tuple[bytes, ...]:
        """``out`` as one value per key of :meth:`keys`."""
        ...

    def decode(self, values: Sequence[bytes]) -> Out:
        """The output stored as ``values`` (one per key)."""
        ...

    # Optional: ``finish(items, outputs) -> outputs``, applied by :func:`cached_map` to every
    # batch's outputs, computed or read from the cache (what depends on the items' order).


@dataclass(frozen=True)
class MapCount:
    """What one :func:`cached_map` call did, counted per stored value (key)."""

    computed: int = 0
    hits: int = 0


def cached_map(
    stage: Stage[In, Out], items: Sequence[In], cache: Cache
) -> tuple[list[Out], MapCount]:
    """``stage.compute`` over ``items`` through ``cache``: hits decoded, misses computed and stored.

    An item counts as a hit only when every one of its keys is stored. Items
    without keys (``None``) are always computed (and count one computation each).
    A stage's optional ``finish(items, outputs)`` then runs over the whole batch, hits
    included.
    """
    out: list[Out | None] = [None] * len(items)
    missing: list[int] = []
    keys: list[tuple[str, ...] | None] = [stage.keys(it) for it in items]
    hits = 0
    for i, ks in enumerate(keys):
        if ks is None:
            missing.append(i)
            continue
        values = [cache.get(stage.namespace, k) for k in ks]
        if any(v is None for v in values):
            missing.append(i)
            continue
        out[i] = stage.decode([v for v in values if v is not None])
        hits += len(ks)
    computed = 0
    if missing:
        fresh = stage.compute([items[i] for i in missing])
        entries: list[tuple[str, bytes]] = []
        for i, value in zip(missing, fresh, strict=True):
            out[i] = value
            ks = keys[i]
            if ks is None:
                computed += 1
                continue
            computed += len(ks)
            entries.extend(zip(ks, stage.encode(value), strict=True))
        if entries:
            cache.put_many(stage.namespace, entries)
    done = [o for o in out if o is not None]
    finish = getattr(stage, "finish", None)
    if finish is not None:
        done = finish(items, done)
    return done, MapCount(computed, hits)


__all__ = ["MapCount", "Stage", "cached_map"]
