"""The ``openai`` backend: any OpenAI-compatible chat server over ``httpx``.

Works with OpenAI, vLLM, Ollama, llama.cpp's server and LM Studio. Async with a
pooled client and a concurrency limit; retries 408/429/5xx, timeouts, broken
connections and malformed bodies with exponential backoff and jitter,
honouring ``Retry-After``. The API key is read from the environment variable
*named* by ``api_key_env`` when a request is sent and kept nowhere else.
"""

from __future__ import annotations

import asyncio
import contextlib
import email.utils
import os
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import httpx

from logscan.errors import ConfigError, LLMError
from logscan.llm.base import LLMRequest, LLMResponse
from logscan.llm.parse import label_probability

RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504, 520, 522, 524})


@dataclass
class HTTPStats:
    """Counters of one backend: HTTP attempts, retries, final failures."""

    attempts: int = 0
    retries: int = 0
    failures: int = 0


def retry_after_s(value: str | None) -> float | None:
    """``Retry-After`` as seconds (delta-seconds or an HTTP date), ``None`` if absent or bad."""
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


class _Retryable(Exception):
    def __init__(self, cause: str, wait_s: float | None = None) -> None:
        super().__init__(cause)
        self.wait_s = wait_s


class OpenAIBackend:
    """Chat completions against ``{base_url}/chat/completions``."""

    name: ClassVar[str] = "openai"

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000/v1",
        model: str = "",
        api_key_env: str | None = None,
        timeout_s: float = 60.0,
        max_retries: int = 4,
        concurrency: int = 8,
        structured: bool = True,
        logprobs: bool = False,
        backoff_s: float = 0.5,
        backoff_max_s: float = 30.0,
        retry_after_max_s: float = 120.0,
    ) -> None:
        if not model:
            raise ConfigError("openai backend needs option 'model' (the served model name)")
        if not base_url.startswith(("http://", "https://")):
            raise ConfigError(f"openai backend: base_url {base_url!r} is not an http(s) URL")
        if api_key_env is not None and (
            not api_key_env or "=" in api_key_env or " " in api_key_env
        ):
            raise ConfigError(
                f"openai backend: api_key_env must be an environment variable NAME, got {api_key_env!r}"
            )
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.api_key_env = api_key_env or None
        self.timeout_s = float(timeout_s)
        self.max_retries = max(0, int(max_retries))
        self.concurrency = max(1, int(concurrency))
        self.structured = structured
        self.logprobs = logprobs
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.retry_after_max_s = retry_after_max_s
        self.stats = HTTPStats()
        self._schema_ok = True
        self._client: httpx.AsyncClient | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sem: asyncio.Semaphore | None = None

    def __repr__(self) -> str:
        return f"OpenAIBackend(base_url={self.base_url!r}, model={self.model!r}, api_key_env={self.api_key_env!r})"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.update(_client=None, _loop=None, _sem=None)
        return state

    @property
    def fingerprint(self) -> Mapping[str, Any]:
        return {"base_url": self.base_url, "model": self.model, "logprobs": self.logprobs}

    # -- connection ---------------------------------------------------------
    def _session(self) -> tuple[httpx.AsyncClient, asyncio.Semaphore]:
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

    def _headers(self) -> dict[str, str]:
        headers = {"Content-Type": "application/json"}
        if self.api_key_env:
            key = os.environ.get(self.api_key_env)
            if not key:
                raise LLMError(
                    f"openai backend: environment variable {self.api_key_env!r} (option "
                    "'api_key_env') is not set"
                )
            headers["Authorization"] = f"Bearer {key}"
        return headers

    def _body(self, req: LLMRequest) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [dict(m) for m in req.messages],
            "temperature": req.temperature,
            "max_tokens": req.max_tokens,
        }
        if req.seed is not None:
            body["seed"] = req.seed
        if req.json_schema is not None and self.structured and self._schema_ok:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "verdict", "schema": dict(req.json_schema), "strict": True},
            }
        if req.logprobs or self.logprobs:
            body["logprobs"] = True
            body["top_logprobs"] = 5
        return body

    # -- requests -----------------------------------------------------------
    async def complete(self, request: LLMRequest) -> LLMResponse:
        """POST one chat completion, retrying transient faults; :class:`LLMError` at the end."""
        client, sem = self._session()
        url = f"{self.base_url}/chat/completions"
        last = ""
        attempt = 0
        while True:
            body = self._body(request)
            try:
                async with sem:
                    self.stats.attempts += 1
                    return await self._once(client, url, body)
            except _Retryable as err:
                last = str(err)
                if attempt >= self.max_retries:
                    break
                delay = min(self.backoff_max_s, self.backoff_s * 2**attempt)
                delay *= random.uniform(0.5, 1.0)
                if err.wait_s is not None:
                    delay = min(max(delay, err.wait_s), self.retry_after_max_s)
                attempt += 1
                self.stats.retries += 1
                await asyncio.sleep(delay)
            except _SchemaRefused:
                self._schema_ok = False  # the server lacks json_schema: ask for free text
        self.stats.failures += 1
        raise LLMError(f"{url!r}: {last} (after {attempt + 1} attempts)")

    async def _once(self, client: httpx.AsyncClient, url: str, body: dict[str, Any]) -> LLMResponse:
        try:
            resp = await client.post(url, json=body, headers=self._headers())
        except httpx.TimeoutException as err:
            raise _Retryable(
                f"timed out after {self.timeout_s:g} s ({type(err).__name__})"
            ) from err
        except httpx.TransportError as err:
            raise _Retryable(f"connection failed: {type(err).__name__}: {err}") from err
        if resp.status_code in RETRY_STATUS:
            raise _Retryable(
                f"HTTP {resp.status_code}", retry_after_s(resp.headers.get("retry-after"))
            )
        if resp.status_code == 400 and "response_format" in body:
            raise _SchemaRefused()
        if resp.status_code >= 400:
            raise LLMError(f"{url!r}: HTTP {resp.status_code}: {resp.text[:200]!r}")
        try:
            data = resp.json()
            choice = data["choices"][0]
            text = choice["message"]["content"] or ""
        except (ValueError, KeyError, IndexError, TypeError) as err:
            raise _Retryable(f"malformed response body ({type(err).__name__})") from err
        p = None
        content = (
            (choice.get("logprobs") or {}).get("content") if isinstance(choice, dict) else None
        )
        if content:
            tokens = [
                (
                    str(t.get("token", "")),
                    float(t.get("logprob", 0.0)),
                    [
                        (str(a.get("token", "")), float(a.get("logprob", -99)))
                        for a in t.get("top_logprobs") or []
                    ],
                )
                for t in content
                if isinstance(t, dict)
            ]
            p = label_probability(tokens)
        usage = {k: int(v) for k, v in (data.get("usage") or {}).items() if isinstance(v, int)}
        return LLMResponse(
            text=text,
            p_anomaly=p,
            model=str(data.get("model") or self.model),
            structured="response_format" in body,
            usage=usage,
        )


class _SchemaRefused(Exception):
    """The server answered 400 to ``response_format``."""


__all__ = ["RETRY_STATUS", "HTTPStats", "OpenAIBackend", "retry_after_s"]
