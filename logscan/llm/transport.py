"""The ``openai`` backend's HTTP transport: one object for session, headers, send, retry and breaker.

Chat completions (:mod:`logscan.llm.openai_compat`) and label scoring
(:mod:`logscan.llm.label_scoring`) both go through it, so that they share the
pooled client, the concurrency limit, the counters, the request records and
the circuit breaker of one endpoint. Faults are read by
:func:`~logscan.llm.http_faults.classify_error`.

Concurrency is an :class:`~logscan.llm.concurrency.AdaptiveLimit`: learned from
the server's slots where it says (llama.cpp's ``/props`` or ``/slots``), else
adapted. A caller that holds a lease (:meth:`HTTPTransport.slot`: the monitor,
for all the requests of one description) is not asked to take another.

``timeout_s`` is a limit on *silence*: a request fails with a timeout only when
neither it nor any other request to the endpoint received a byte for that long,
so a request queued behind others at the server is not a stalled one. A
request logscan stops waiting for is closed (a streaming server then stops
working on it) and recorded as abandoned.

The API key is read from the environment variable *named* by ``api_key_env``
when a request is sent and kept nowhere else.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
import re
import time
from collections.abc import AsyncIterator, Awaitable, Mapping
from contextvars import ContextVar
from typing import Any, TypeVar

import httpx

from logscan.llm.breaker import CircuitBreaker
from logscan.llm.concurrency import AdaptiveLimit
from logscan.llm.http_faults import HTTPStats, Retryable, classify_error
from logscan.llm.streaming import REQUEST_TAG, RequestRecord, StreamReader

T = TypeVar("T")

#: The limit whose lease the running task holds (requests under it take no other).
_HELD: ContextVar[AdaptiveLimit | None] = ContextVar("logscan_llm_lease", default=None)


class _Watch:
    """When a request last received a byte of its own."""

    def __init__(self) -> None:
        self.own_at = time.monotonic()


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
        adaptive: bool = True,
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
        self.limit = AdaptiveLimit(self.concurrency, adaptive=adaptive)
        #: Every request sent (answers, retries, refusals, label scoring), in order.
        self.records: list[RequestRecord] = []
        self._epoch: float | None = None  # perf_counter of the first request (records' sent_s)
        #: When any request to the endpoint last received a byte (monotonic).
        self.progress_at = 0.0
        self.poll_s = max(0.02, min(0.25, self.timeout_s / 8))
        self._capacity_probed = not adaptive
        self._client: httpx.AsyncClient | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        fixed = self.limit.source == "config"
        state.update(
            _client=None, _loop=None, limit=AdaptiveLimit(self.concurrency, adaptive=not fixed)
        )
        state["_capacity_probed"] = fixed
        return state

    # -- connection ---------------------------------------------------------
    def client(self) -> httpx.AsyncClient:
        """The pooled client of the running loop (opened on first use)."""
        loop = asyncio.get_running_loop()
        if self._client is None or self._loop is not loop:
            limits = httpx.Limits(
                max_connections=self.concurrency + 2,
                max_keepalive_connections=self.concurrency + 2,
            )
            timeout = httpx.Timeout(None, connect=self.timeout_s, write=self.timeout_s)
            self._client = httpx.AsyncClient(timeout=timeout, limits=limits)
            self._loop = loop
        return self._client

    async def aclose(self) -> None:
        """Close the pooled client of the running loop (a new one opens on the next request)."""
        client, self._client, self._loop = self._client, None, None
        if client is not None:
            with contextlib.suppress(RuntimeError):  # a client of a closed loop
                await client.aclose()

    @property
    def root_url(self) -> str:
        """The server's root (the base URL without its ``/v1``)."""
        return re.sub(r"/v\d+$", "", self.base_url)

    async def ensure_capacity(self) -> None:
        """Ask the server once how many requests it serves at once (llama.cpp: slots)."""
        if self._capacity_probed:
            return
        self._capacity_probed = True
        slots = await self.probe_slots()
        if slots is not None:
            self.limit.learn_slots(slots)

    async def probe_slots(self) -> int | None:
        """``total_slots`` of ``/props``, else the length of ``/slots``; ``None`` if neither says."""
        client = self.client()
        for path in ("props", "slots"):
            try:
                resp = await client.get(
                    f"{self.root_url}/{path}",
                    headers=self.headers(),
                    timeout=min(5.0, self.timeout_s),
                )
                data = resp.json() if resp.status_code == 200 else None
            except (httpx.HTTPError, ValueError):
                continue
            if path == "props" and isinstance(data, dict):
                n = data.get("total_slots")
                if isinstance(n, int) and not isinstance(n, bool) and n > 0:
                    return n
            if path == "slots" and isinstance(data, list) and data:
                return len(data)
        return None

    @contextlib.asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        """A lease of the endpoint's concurrency, for one or several requests in a row."""
        if _HELD.get() is self.limit:
            yield
            return
        await self.limit.acquire()
        token = _HELD.set(self.limit)
        try:
            # the first lease asks the server its capacity; an adaptive limit starts at 1,
            # so the others wait in order behind it
            await self.ensure_capacity()
            yield
        finally:
            _HELD.reset(token)
            self.limit.release()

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

    def touch(self, watch: _Watch | None = None) -> None:
        """A byte came from the server: it is working."""
        now = time.monotonic()
        self.progress_at = now
        if watch is not None:
            watch.own_at = now

    async def _watched(self, work: Awaitable[T], watch: _Watch, in_flight: int) -> T:
        """``work``, cut when the endpoint has been silent for ``timeout_s`` (see the module
        docstring), or the request itself for ``timeout_s`` per request ahead of it."""
        task = asyncio.ensure_future(work)
        try:
            while True:
                done, _ = await asyncio.wait({task}, timeout=self.poll_s)
                if done:
                    return task.result()
                now = time.monotonic()
                quiet = now - max(watch.own_at, self.progress_at)
                own = now - watch.own_at
                if quiet >= self.timeout_s or own >= self.timeout_s * (in_flight + 1):
                    raise Retryable(
                        "timeout",
                        f"no answer for {min(quiet, own):.0f} s (timeout_s = {self.timeout_s:g})",
                    )
        finally:
            if not task.done():
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task

    async def request(
        self, url: str, body: Mapping[str, Any], *, stream: bool = False
    ) -> dict[str, Any]:
        """One POST (no retry): the JSON body of the answer (a stream joined into one).

        Every call is recorded (:attr:`records`) and tells the concurrency limit how it
        went. Raises :class:`Retryable` (timeout, refused or broken connection, a
        retryable status, a malformed body, an answer cut short), :class:`Refused` or
        :class:`Fatal` as :func:`classify_error` reads the status.
        """
        client = self.client()
        # more leases out than the limit allows now (it was lowered): wait for the wire
        await self.limit.on_wire(
            wait=_HELD.get() is self.limit and self.limit.in_use > self.limit.limit
        )
        try:
            return await self._request(client, url, body, stream)
        finally:
            self.limit.off_wire()

    async def _request(
        self, client: httpx.AsyncClient, url: str, body: Mapping[str, Any], stream: bool
    ) -> dict[str, Any]:
        rec = RequestRecord(
            path=url.removeprefix(self.base_url),
            tag=REQUEST_TAG.get(),
            in_flight=max(1, self.limit.in_use),
            streamed=stream,
        )
        self.records.append(rec)
        self.stats.attempts += 1
        watch = _Watch()
        t0 = time.perf_counter()
        self._epoch = t0 if self._epoch is None else self._epoch
        rec.sent_s = t0 - self._epoch
        try:
            if stream:
                data = await self._watched(
                    self._stream(client, url, body, rec, watch, t0), watch, rec.in_flight
                )
            else:
                data = await self._watched(self._post(client, url, body, rec), watch, rec.in_flight)
        except Retryable as err:
            rec.outcome = err.kind
            rec.abandoned = err.kind == "timeout"
            if err.kind == "interrupted":
                self.limit.interrupted(rec.in_flight)
            else:
                self.limit.overload(err.kind)
            raise
        except asyncio.CancelledError:
            rec.outcome, rec.abandoned = "cancelled", True
            raise
        except Exception as err:
            rec.outcome = str(getattr(err, "kind", None) or getattr(err, "field", "error"))
            raise
        finally:
            rec.total_s = time.perf_counter() - t0
        self.touch(watch)
        rec.learn(data)
        ttft = rec.ttft_s if rec.ttft_s is not None else rec.total_s
        self.limit.success(ttft, rec.in_flight, rec.total_s)
        return data

    def _fault(self, resp: httpx.Response, url: str, body: Mapping[str, Any]) -> None:
        classify_error(
            resp.status_code,
            self.redact(resp.text),
            dict(body),
            resp.headers.get("retry-after"),
            model=str(body.get("model", "")),
            url=url,
            auth_cause=self.auth_cause,
        )

    async def _post(
        self, client: httpx.AsyncClient, url: str, body: Mapping[str, Any], rec: RequestRecord
    ) -> dict[str, Any]:
        resp = await self.send(client, url, body)
        rec.status = resp.status_code
        return _json_object(resp.content)

    async def _stream(
        self,
        client: httpx.AsyncClient,
        url: str,
        body: Mapping[str, Any],
        rec: RequestRecord,
        watch: _Watch,
        t0: float,
    ) -> dict[str, Any]:
        try:
            async with client.stream("POST", url, json=dict(body), headers=self.headers()) as resp:
                rec.status = resp.status_code
                if resp.status_code >= 400:
                    await resp.aread()
                    self._fault(resp, url, body)
                if "text/event-stream" not in resp.headers.get("content-type", ""):
                    rec.streamed = False  # the server answered in one piece
                    return _json_object(await resp.aread())
                reader = StreamReader()
                async for line in resp.aiter_lines():
                    try:
                        data = reader.feed(line)
                    except ValueError as err:
                        raise Retryable("malformed", f"malformed stream chunk ({err})") from err
                    if data:
                        self.touch(watch)
                        if reader.first_token and rec.ttft_s is None:
                            rec.ttft_s = time.perf_counter() - t0
                    if reader.done:
                        break
        except httpx.TransportError as err:
            raise _transport_fault(err, self.timeout_s) from err
        if not reader.finished:
            if reader.done:
                raise Retryable("interrupted", "the server ended the answer before it finished")
            raise Retryable("connection", "the stream ended before the answer did")
        out = reader.body()
        if "usage" not in out:  # one chunk per token where the server sends no usage
            out["usage"] = {"completion_tokens": max(0, reader.chunks - 1)}
        return out

    async def send(
        self, client: httpx.AsyncClient, url: str, body: Mapping[str, Any]
    ) -> httpx.Response:
        """POST ``body``; a transport failure or an error status becomes a fault, else the response.

        Raises :class:`Retryable` (timeout, refused connection, broken connection, retryable
        status), :class:`Refused` or :class:`Fatal` as :func:`classify_error` reads the status.
        """
        try:
            resp = await client.post(url, json=dict(body), headers=self.headers())
        except httpx.TransportError as err:
            raise _transport_fault(err, self.timeout_s) from err
        if resp.status_code >= 400:
            self._fault(resp, url, body)
        return resp

    async def post_json(
        self, path: str, body: Mapping[str, Any]
    ) -> tuple[dict[str, Any], int, int]:
        """POST under the concurrency limit, retrying transient faults: ``(json, attempts, retries)``.

        Raises :class:`Refused` or :class:`Fatal` (never retried) and the last
        :class:`Retryable` once the retries are spent.
        """
        url = self.url(path)
        attempts = retries = 0
        async with self.slot():
            while True:
                try:
                    attempts += 1
                    return await self.request(url, body), attempts, retries
                except Retryable as err:
                    if retries >= self.max_retries:
                        raise
                    delay = self.retry_delay(retries, err.wait_s)
                    retries += 1
                    self.stats.retries += 1
                    await asyncio.sleep(delay)

    async def post_quietly(self, url: str, payload: Mapping[str, Any]) -> httpx.Response | None:
        """One POST outside the limit and the fault reading (a probe); ``None`` when it failed."""
        client = self.client()
        try:
            resp = await client.post(
                url, json=dict(payload), headers=self.headers(), timeout=self.timeout_s
            )
        except httpx.HTTPError:
            return None
        self.stats.attempts += 1
        return resp


def _json_object(raw: bytes) -> dict[str, Any]:
    import json

    try:
        data = json.loads(raw)
    except ValueError as err:
        raise Retryable("malformed", "malformed response body") from err
    if not isinstance(data, dict):
        raise Retryable("malformed", "response body is not a JSON object")
    return data


def _transport_fault(err: httpx.TransportError, timeout_s: float) -> Retryable:
    if isinstance(err, httpx.TimeoutException):
        return Retryable("timeout", f"timed out after {timeout_s:g} s ({type(err).__name__})")
    if isinstance(err, httpx.ConnectError):
        return Retryable("connect", f"cannot connect: {err or type(err).__name__}")
    return Retryable("connection", f"connection failed: {type(err).__name__}: {err}")


__all__ = ["REQUEST_TAG", "HTTPTransport"]
