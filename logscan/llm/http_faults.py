"""How the ``openai`` backend reads HTTP faults: refusals, fatal kinds, retryable ones.

A refusal names a request field (see :func:`~logscan.llm.capabilities.refused_field`)
and moves the backend to the next mode; a fatal fault (auth, unknown model, wrong
URL, other 4xx) is never retried and counts for the circuit breaker per attempt;
a retryable one (408/429/5xx, timeouts, broken connections, malformed bodies) is
retried with backoff.
"""

from __future__ import annotations

import email.utils
import ipaddress
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import httpx

from logscan.llm.base import LLMResponse
from logscan.llm.capabilities import refused_field
from logscan.llm.parse import stream_probability

if TYPE_CHECKING:
    from logscan.llm.openai_compat import OpenAIBackend


@dataclass
class HTTPStats:
    """Counters of one backend: requests sent, retries, final failures, skipped by the breaker."""

    attempts: int = 0
    retries: int = 0
    failures: int = 0
    skipped: int = 0


RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504, 520, 522, 524})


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


def is_local_url(url: str) -> bool:
    """Loopback, private or link-local address, ``localhost``, or a dotless/``.local`` host name."""
    host = (urlsplit(url).hostname or "").lower()
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return (
            host == "localhost"
            or "." not in host
            or host.endswith((".localhost", ".local", ".internal", ".lan", ".home.arpa"))
        )
    return ip.is_loopback or ip.is_private or ip.is_link_local


def clip(text: str, limit: int = 200) -> str:
    return " ".join(text.split())[:limit]


class Retryable(Exception):
    def __init__(self, kind: str, cause: str, wait_s: float | None = None) -> None:
        super().__init__(cause)
        self.kind, self.cause, self.wait_s = kind, cause, wait_s


class Fatal(Exception):
    def __init__(self, kind: str, cause: str) -> None:
        super().__init__(cause)
        self.kind, self.cause = kind, cause


class Refused(Exception):
    def __init__(self, field: str, cause: str) -> None:
        super().__init__(cause)
        self.field, self.cause = field, cause


def classify_error(
    status: int,
    text: str,
    body: Mapping[str, Any],
    retry_after: str | None,
    *,
    model: str,
    url: str,
    auth_cause: Callable[[int, str], str],
) -> None:
    """Raise what an HTTP error status means: a refusal, a fatal kind, or a retryable fault."""
    snippet = clip(text)
    field = refused_field(status, text, body)
    if field is not None:
        raise Refused(field, f"HTTP {status}: {snippet!r}")
    if status in (401, 403):
        raise Fatal("auth", auth_cause(status, snippet))
    if status == 404:
        if "model" in text.lower():
            raise Fatal("model", f"HTTP 404: model {model!r} is not served here: {snippet!r}")
        raise Fatal(
            "not_found",
            f"HTTP 404 for {url!r}: is the base URL right (it usually ends in /v1)? {snippet!r}",
        )
    if status in RETRY_STATUS:
        raise Retryable(f"http_{status}", f"HTTP {status}", retry_after_s(retry_after))
    raise Fatal("bad_request", f"HTTP {status}: {snippet!r}")


async def send(
    backend: OpenAIBackend, client: httpx.AsyncClient, url: str, body: Mapping[str, Any]
) -> httpx.Response:
    """POST ``body``; a transport failure or an error status becomes a fault, else the response.

    Raises :class:`Retryable` (timeout, refused connection, broken connection, retryable
    status), :class:`Refused` or :class:`Fatal` as :func:`classify_error` reads the status.
    """
    try:
        resp = await client.post(url, json=dict(body), headers=backend.headers())
    except httpx.TimeoutException as err:
        raise Retryable(
            "timeout", f"timed out after {backend.timeout_s:g} s ({type(err).__name__})"
        ) from err
    except httpx.ConnectError as err:
        raise Retryable("connect", f"cannot connect: {err or type(err).__name__}") from err
    except httpx.TransportError as err:
        raise Retryable("connection", f"connection failed: {type(err).__name__}: {err}") from err
    if resp.status_code >= 400:
        classify_error(
            resp.status_code,
            backend.redact(resp.text),
            dict(body),
            resp.headers.get("retry-after"),
            model=backend.model,
            url=url,
            auth_cause=backend.auth_cause,
        )
    return resp


async def post_chat(
    backend: OpenAIBackend, client: httpx.AsyncClient, url: str, body: dict[str, Any]
) -> tuple[list[LLMResponse], bool]:
    """POST one chat body: its choices as responses (several with ``n``), and whether logprobs came.

    Raises :class:`Refused`, :class:`Fatal` or :class:`Retryable` for what went wrong.
    """
    resp = await send(backend, client, url, body)
    try:
        data = resp.json()
        choices = sorted(data["choices"], key=lambda c: int(c.get("index") or 0))
        texts = [c["message"]["content"] or "" for c in choices]
        if not texts:
            raise IndexError("no choices")
    except (ValueError, KeyError, IndexError, TypeError, AttributeError) as err:
        raise Retryable("malformed", f"malformed response body ({type(err).__name__})") from err
    usage = {k: int(v) for k, v in (data.get("usage") or {}).items() if isinstance(v, int)}
    out, had_logprobs = [], False
    for choice, text in zip(choices, texts, strict=True):
        p, had = stream_probability(choice)
        had_logprobs = had_logprobs or had
        out.append(
            LLMResponse(
                text=text,
                p_anomaly=p,
                model=str(data.get("model") or backend.model),
                structured="response_format" in body,
                usage=usage,
            )
        )
    return out, had_logprobs


__all__ = [
    "RETRY_STATUS",
    "Fatal",
    "HTTPStats",
    "Refused",
    "Retryable",
    "classify_error",
    "clip",
    "is_local_url",
    "post_chat",
    "retry_after_s",
    "send",
]
