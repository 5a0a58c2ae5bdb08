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
from typing import Any
from urllib.parse import urlsplit

from logscan.llm.capabilities import refused_field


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


__all__ = [
    "RETRY_STATUS",
    "Fatal",
    "HTTPStats",
    "Refused",
    "Retryable",
    "classify_error",
    "clip",
    "is_local_url",
    "retry_after_s",
]
