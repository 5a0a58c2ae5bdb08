"""The Ray side of the shared LLM limit: a client of a ``LeaseLimiter`` running as a Ray actor.

The limiter and the backend wrapper live in :mod:`logscan.llm.limited`.
"""

from __future__ import annotations

from typing import Any

from logscan.llm.limited import REQUEST_METHODS, LeaseLimiter, LimitedBackend, Limiter


class ActorLimiter:
    """Client side of a :class:`LeaseLimiter` running as a Ray actor (picklable)."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle

    async def acquire(self) -> int:
        return int(await self.handle.acquire.remote())

    async def release(self, lease: int) -> None:
        await self.handle.release.remote(lease)

    def acquire_sync(self) -> int:
        import ray

        return int(ray.get(self.handle.acquire.remote()))

    def release_sync(self, lease: int) -> None:
        import ray

        ray.get(self.handle.release.remote(lease))


__all__ = ["REQUEST_METHODS", "ActorLimiter", "LeaseLimiter", "LimitedBackend", "Limiter"]
