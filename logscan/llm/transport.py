"""The ``openai`` backend's HTTP transport: one object for session, headers, send, retry and breaker.

Chat completions (:mod:`logscan.llm.openai_compat`) and label scoring
(:mod:`logscan.llm.label_scoring`) both go through it, so that they share the
pooled client, the concurrency limit, the counters and the circuit breaker of
one endpoint. Faults are read by :func:`~logscan.llm.http_faults.classify_error`.

The API key is read from the environment variable *named* by ``api_key_env``
when a request is sent and kept nowhere else.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
from collections.abc import Mapping
from typing import Any

import httpx

from logscan.llm.breaker import CircuitBreaker
from logscan.llm.http_faults import HTTPStats, Retryable, classify_error


class HTTPTransport:
    """POSTs JSON to one OpenAI-compatible endpoint: pooled per event loop, limited, retried."""

    def __init__(
        self,
        base_url: str,
        api_key_env: str | None = None,
        timeout_s: float = 60.0,
        max_retries: int = 4,
        concurrency: int = 8,
        backoff_s: float = 0.5,
        backoff_max_s: float = 30.0,
        retry_after_max_s: float = 120.0,
        breaker_threshold: int = 3,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.api_key_env = api_key_env or None
        self.timeout_s = float(timeout_s)
        self.max_retries = max(0, int(max_retries))
        self.concurrency = max(1, int(concurrency))
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.retry_after_max_s = retry_after_max_s
        self.stats = HTTPStats()
        self.breaker = CircuitBreaker(self.base_url, breaker_threshold)
        self._client: httpx.AsyncClient | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sem: asyncio.Semaphore | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.update(_client=None, _loop=None, _sem=None)
        return state

    # -- connection ---------------------------------------------------------
    def session(self) -> tuple[httpx.AsyncClient, asyncio.Semaphore]:
        """The pooled client and the concurrency limit of the running loop (opened on first use)."""
        loop = asyncio.get_running_loop()
        if self._client is None or self._loop is not loop or self._sem is None:
            limits = httpx.Limits(
                max_connections=self.concurrency, max_keepalive_connections=self.concurrency
            )
            self._client = httpx.AsyncClient(timeout=httpx.Timeout(self.timeout_s), limits=limits)
            self._sem = asyncio.Semaphore(self.concurrency)
            self._loop = loop
        return self._client, self._sem

    async def aclose(self) -> None:
        """Close the pooled client of the running loop (a new one opens on the next request)."""
        client, self._client, self._loop, self._sem = self._client, None, None, None
        if client is not None:
            with contextlib.suppress(RuntimeError):  # a client of a closed loop
                await client.aclose()

    # -- key and headers ----------------------------------------------------
    def _key(self) -> str:
        return os.environ.get(self.api_key_env, "") if self.api_key_env else ""

    def has_key(self) -> bool:
        """Whether the key variable is set (the key itself is never returned)."""
        return bool(self._key())

    def redact(self, text: str) -> str:
        """``text`` with the API key (a server may echo it) replaced by ``***``."""
        key = self._key()
        return text.replace(key, "***") if key else text

    def headers(self) -> dict[str, str]:
        """Request headers; ``Authorization`` only when the key variable is set."""
        headers = {"Content-Type": "application/json"}
        key = self._key()
        if key:
            headers["Authorization"] = f"Bearer {key}"
        return headers

    def auth_cause(self, status: int, snippet: str) -> str:
        """Why the server refused the request for want of (or despite) a key."""
        if not self._key():
            where = (
                f"environment variable {self.api_key_env!r} is not set"
                if self.api_key_env
                else "no llm.api_key_env is configured"
            )
            return f"HTTP {status}: the server wants an API key and none was sent ({where}): {snippet!r}"
        return f"HTTP {status}: the API key in {self.api_key_env!r} was refused: {snippet!r}"

    def url(self, path: str) -> str:
        return f"{self.base_url}/{path.lstrip('/')}"

    # -- requests -----------------------------------------------------------
    def retry_delay(self, retry: int, wait_s: float | None) -> float:
        """Seconds before retry ``retry + 1``: jittered exponential backoff, raised to a
        server's ``Retry-After`` (``wait_s``) up to ``retry_after_max_s``."""
        delay = min(self.backoff_max_s, self.backoff_s * 2**retry) * random.uniform(0.5, 1.0)
        if wait_s is not None:
            delay = min(max(delay, wait_s), self.retry_after_max_s)
        return delay

    async def send(
        self, client: httpx.AsyncClient, url: str, body: Mapping[str, Any]
    ) -> httpx.Response:
        """POST ``body``; a transport failure or an error status becomes a fault, else the response.

        Raises :class:`Retryable` (timeout, refused connection, broken connection, retryable
        status), :class:`Refused` or :class:`Fatal` as :func:`classify_error` reads the status.
        """
        try:
            resp = await client.post(url, json=dict(body), headers=self.headers())
        except httpx.TimeoutException as err:
            raise Retryable(
                "timeout", f"timed out after {self.timeout_s:g} s ({type(err).__name__})"
            ) from err
        except httpx.ConnectError as err:
            raise Retryable("connect", f"cannot connect: {err or type(err).__name__}") from err
        except httpx.TransportError as err:
            raise Retryable(
                "connection", f"connection failed: {type(err).__name__}: {err}"
            ) from err
        if resp.status_code >= 400:
            classify_error(
                resp.status_code,
                self.redact(resp.text),
                dict(body),
                resp.headers.get("retry-after"),
                model=str(body.get("model", "")),
                url=url,
                auth_cause=self.auth_cause,
            )
        return resp

    async def post_json(
        self, path: str, body: Mapping[str, Any]
    ) -> tuple[dict[str, Any], int, int]:
        """POST under the concurrency limit, retrying transient faults: ``(json, attempts, retries)``.

        Raises :class:`Refused` or :class:`Fatal` (never retried) and the last
        :class:`Retryable` once the retries are spent.
        """
        client, sem = self.session()
        url = self.url(path)
        attempts = retries = 0
        while True:
            try:
                async with sem:
                    attempts += 1
                    self.stats.attempts += 1
                    resp = await self.send(client, url, body)
                try:
                    data = resp.json()
                except ValueError as err:
                    raise Retryable("malformed", "malformed response body") from err
                if not isinstance(data, dict):
                    raise Retryable("malformed", "response body is not a JSON object")
                return data, attempts, retries
            except Retryable as err:
                if retries >= self.max_retries:
                    raise
                delay = self.retry_delay(retries, err.wait_s)
                retries += 1
                self.stats.retries += 1
                await asyncio.sleep(delay)

    async def post_quietly(self, url: str, payload: Mapping[str, Any]) -> httpx.Response | None:
        """One POST outside the limit and the fault reading (a probe); ``None`` when it failed."""
        client, _ = self.session()
        try:
            resp = await client.post(url, json=dict(payload), headers=self.headers())
        except httpx.HTTPError:
            return None
        self.stats.attempts += 1
        return resp


__all__ = ["HTTPTransport"]
