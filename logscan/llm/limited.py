"""``LimitedBackend``: an LLM backend whose every request first takes a lease from a limiter.

One concurrency and rate limit for an LLM endpoint, shared by every worker of a
scan: :class:`LeaseLimiter` is plain asyncio (at most ``max_concurrent`` leases
out at once, grants spaced ``1 / requests_per_s`` apart, a lease never released
expires after ``lease_s`` so a crashed worker cannot leak capacity). The scan
context wraps the backend of a shared endpoint in :class:`LimitedBackend` when
it is given a limiter (on Ray: a client of one ``LeaseLimiter`` actor per scan,
:class:`logscan.distributed.limiter.ActorLimiter`), so fifty workers with
``llm.concurrency = 8`` still send at most eight requests at a time.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import inspect
import itertools
import time
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

from logscan.errors import ConfigError

#: Backend methods that send a request to the endpoint (the rest pass through).
REQUEST_METHODS: frozenset[str] = frozenset(
    {"complete", "acomplete", "chat", "achat", "generate", "agenerate", "request", "arequest"}
)


class LeaseLimiter:
    """Hands out leases: bounded in number, spaced in time, reclaimed on expiry."""

    def __init__(
        self,
        max_concurrent: int,
        requests_per_s: float | None = None,
        lease_s: float = 600.0,
    ) -> None:
        if max_concurrent < 1:
            raise ConfigError(f"LLM limiter: max_concurrent must be >= 1, got {max_concurrent!r}")
        if requests_per_s is not None and requests_per_s <= 0:
            raise ConfigError(f"LLM limiter: requests_per_s must be > 0, got {requests_per_s!r}")
        self.max_concurrent = int(max_concurrent)
        self.requests_per_s = requests_per_s
        self.lease_s = float(lease_s)
        self._leases: dict[int, float] = {}
        self._ids = itertools.count(1)
        self._cond: asyncio.Condition | None = None
        self._next_grant = 0.0
        self.granted = 0
        self.expired = 0
        self.peak = 0

    def _condition(self) -> asyncio.Condition:
        if self._cond is None:  # bound to the running loop on first use
            self._cond = asyncio.Condition()
        return self._cond

    def _expire(self, now: float) -> None:
        for lease, deadline in list(self._leases.items()):
            if deadline <= now:
                del self._leases[lease]
                self.expired += 1

    async def acquire(self) -> int:
        """Wait for a free slot (and the rate), return a lease id for :meth:`release`."""
        cond = self._condition()
        async with cond:
            while True:
                now = time.monotonic()
                self._expire(now)
                if len(self._leases) < self.max_concurrent:
                    break
                wait = min(self._leases.values()) - now
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(cond.wait(), timeout=max(wait, 0.001))
            lease = next(self._ids)
            self._leases[lease] = time.monotonic() + self.lease_s
            self.granted += 1
            self.peak = max(self.peak, len(self._leases))
            delay = 0.0
            if self.requests_per_s:
                now = time.monotonic()
                slot = max(now, self._next_grant)
                self._next_grant = slot + 1.0 / self.requests_per_s
                delay = slot - now
        if delay > 0:
            await asyncio.sleep(delay)
        return lease

    async def release(self, lease: int) -> None:
        cond = self._condition()
        async with cond:
            self._leases.pop(lease, None)
            cond.notify_all()

    async def stats(self) -> dict[str, Any]:
        return {
            "max_concurrent": self.max_concurrent,
            "requests_per_s": self.requests_per_s,
            "granted": self.granted,
            "expired": self.expired,
            "peak": self.peak,
            "active": len(self._leases),
        }


class Limiter(Protocol):
    """What :class:`LimitedBackend` needs: an async acquire/release pair."""

    async def acquire(self) -> int: ...

    async def release(self, lease: int) -> None: ...


class LimitedBackend:
    """Wraps an LLM backend so each request first takes a lease from ``limiter``.

    Request methods (:data:`REQUEST_METHODS`) are wrapped, async ones with
    ``await limiter.acquire()``, sync ones through the actor's blocking calls;
    every other attribute (``name``, ``model``, ``fingerprint``, ``close``)
    passes through, so the monitor's cache keys do not change.
    """

    def __init__(self, inner: Any, limiter: Limiter) -> None:
        self._inner = inner
        self._limiter = limiter
        self.requests = 0

    @property
    def inner(self) -> Any:
        return self._inner

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._inner, name)
        if name not in REQUEST_METHODS or not callable(value):
            return value
        if inspect.iscoroutinefunction(value):
            return self._wrap_async(value)
        return self._wrap_sync(value)

    def _wrap_async(self, fn: Callable[..., Awaitable[Any]]) -> Callable[..., Awaitable[Any]]:
        @functools.wraps(fn)
        async def call(*args: Any, **kwargs: Any) -> Any:
            lease = await self._limiter.acquire()
            self.requests += 1
            try:
                return await fn(*args, **kwargs)
            finally:
                await self._limiter.release(lease)

        return call

    def _wrap_sync(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        acquire = getattr(self._limiter, "acquire_sync", None)
        release = getattr(self._limiter, "release_sync", None)
        if acquire is None or release is None:
            return fn

        @functools.wraps(fn)
        def call(*args: Any, **kwargs: Any) -> Any:
            lease = acquire()
            self.requests += 1
            try:
                return fn(*args, **kwargs)
            finally:
                release(lease)

        return call


__all__ = ["REQUEST_METHODS", "LeaseLimiter", "LimitedBackend", "Limiter"]
