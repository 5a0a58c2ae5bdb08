"""Streamed chat answers (server-sent events) and the record kept of every request.

With ``stream: true`` an OpenAI-compatible server sends the answer as
``data: {chunk}`` lines ending in ``data: [DONE]``. :class:`StreamReader` joins
the chunks into the body a non-streamed request would have returned (content,
token logprobs, finish reason, usage, llama.cpp's ``timings``), and notes when
the first token came: the time to first token is measured apart from the
generation, and a request that waits in the server's queue shows as one whose
first token is late, not as a stalled one.

:class:`RequestRecord` is what logscan keeps of each request it sent: tokens,
times, how it ended; :func:`totals` sums them for the scan summary.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from contextvars import ContextVar
from dataclasses import asdict, dataclass, field
from typing import Any

#: What the requests sent now are for (the monitor sets a description's digest).
REQUEST_TAG: ContextVar[str] = ContextVar("logscan_llm_request_tag", default="")


@dataclass
class _Choice:
    parts: list[str] = field(default_factory=list)
    logprobs: list[Any] = field(default_factory=list)
    had_logprobs: bool = False
    finish_reason: str | None = None


class StreamReader:
    """Joins the ``data:`` lines of one streamed chat completion."""

    def __init__(self) -> None:
        self.choices: dict[int, _Choice] = {}
        self.model = ""
        self.usage: dict[str, Any] = {}
        self.timings: dict[str, Any] = {}
        self.done = False
        self.chunks = 0
        self.first_token = False

    def feed(self, line: str) -> bool:
        """Read one line; ``True`` when it carried data (a chunk, or the end)."""
        if not line.startswith("data:"):
            return False  # a comment (": ping"), an event name, a blank separator
        payload = line[5:].strip()
        if payload == "[DONE]":
            self.done = True
            return True
        chunk = json.loads(payload)  # ValueError: the caller's "malformed"
        if not isinstance(chunk, dict):
            raise ValueError("a stream chunk is not a JSON object")
        if "error" in chunk and not chunk.get("choices"):
            raise ValueError(f"error in the stream: {str(chunk['error'])[:200]}")
        self.chunks += 1
        self.model = str(chunk.get("model") or self.model)
        if isinstance(chunk.get("usage"), dict):
            self.usage = chunk["usage"]
        if isinstance(chunk.get("timings"), dict):
            self.timings = chunk["timings"]
        for c in chunk.get("choices") or []:
            if not isinstance(c, dict):
                continue
            ch = self.choices.setdefault(int(c.get("index") or 0), _Choice())
            delta = c.get("delta") or c.get("message") or {}
            text = delta.get("content") if isinstance(delta, dict) else None
            if text:
                ch.parts.append(str(text))
                self.first_token = True
            lp = c.get("logprobs")
            if isinstance(lp, dict) and isinstance(lp.get("content"), list):
                ch.had_logprobs = True
                ch.logprobs.extend(lp["content"])
            if c.get("finish_reason"):
                ch.finish_reason = str(c["finish_reason"])
        return True

    @property
    def finished(self) -> bool:
        """Every choice has a finish reason (the server did not cut the answer short)."""
        return bool(self.choices) and all(c.finish_reason for c in self.choices.values())

    def body(self) -> dict[str, Any]:
        """The non-streamed response body this stream adds up to."""
        choices = []
        for i in sorted(self.choices):
            c = self.choices[i]
            choice: dict[str, Any] = {
                "index": i,
                "message": {"role": "assistant", "content": "".join(c.parts)},
                "finish_reason": c.finish_reason,
            }
            if c.had_logprobs:
                choice["logprobs"] = {"content": c.logprobs}
            choices.append(choice)
        out: dict[str, Any] = {"model": self.model, "choices": choices}
        if self.usage:
            out["usage"] = self.usage
        if self.timings:
            out["timings"] = self.timings
        return out


@dataclass
class RequestRecord:
    """One request logscan sent: what for, how it ended, its tokens and times.

    ``tag``: what it was for (the monitor's description digest; empty for
    probes); ``outcome``: ``ok`` or the fault kind (``timeout``, ``http_429``,
    ``interrupted``, ...); ``in_flight``: requests to the endpoint at the time it
    was sent, itself included; ``ttft_s``: time to first token (streamed
    answers); ``sent_s``: when it was sent, in seconds after the endpoint's first
    request; ``total_s``: send to last byte; ``server_ms``: the server's own
    prompt + generation time where it reports one (llama.cpp's ``timings``);
    ``cached_tokens``: prompt tokens the server took from its prefix cache.
    ``abandoned``: logscan stopped waiting while the server might still work on it.
    """

    path: str
    tag: str = ""
    outcome: str = "ok"
    status: int = 0
    in_flight: int = 1
    streamed: bool = False
    ttft_s: float | None = None
    sent_s: float = 0.0
    total_s: float = 0.0
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    cached_tokens: int | None = None
    server_ms: float | None = None
    abandoned: bool = False

    def learn(self, body: Mapping[str, Any]) -> None:
        """Tokens and server time from a response body (``usage``, ``timings``)."""
        usage = body.get("usage") if isinstance(body.get("usage"), dict) else {}
        timings = body.get("timings") if isinstance(body.get("timings"), dict) else {}
        assert isinstance(usage, dict) and isinstance(timings, dict)
        self.prompt_tokens = _int(usage.get("prompt_tokens"), _int(timings.get("prompt_n")))
        self.completion_tokens = _int(
            usage.get("completion_tokens"), _int(timings.get("predicted_n"))
        )
        details = usage.get("prompt_tokens_details")
        cached = details.get("cached_tokens") if isinstance(details, dict) else None
        self.cached_tokens = _int(cached, _int(timings.get("cache_n")))
        ms = [timings.get("prompt_ms"), timings.get("predicted_ms")]
        if any(isinstance(v, (int, float)) for v in ms):
            self.server_ms = round(sum(float(v) for v in ms if isinstance(v, (int, float))), 1)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("ttft_s", "sent_s", "total_s"):
            if d[k] is not None:
                d[k] = round(float(d[k]), 3)
        return d


def _int(value: Any, default: int | None = None) -> int | None:
    return (
        int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else default
    )


def totals(records: Iterable[RequestRecord]) -> dict[str, int]:
    """The scan summary's sums over ``records`` (tokens; times in milliseconds)."""
    out = {
        "llm_prompt_tokens": 0,
        "llm_completion_tokens": 0,
        "llm_cached_prompt_tokens": 0,
        "llm_request_ms": 0,
        "llm_ttft_ms": 0,
        "llm_server_ms": 0,
        "llm_abandoned": 0,
    }
    for r in records:
        out["llm_prompt_tokens"] += r.prompt_tokens or 0
        out["llm_completion_tokens"] += r.completion_tokens or 0
        out["llm_cached_prompt_tokens"] += r.cached_tokens or 0
        out["llm_request_ms"] += round(1000 * r.total_s)
        out["llm_ttft_ms"] += round(1000 * (r.ttft_s or 0.0))
        out["llm_server_ms"] += round(r.server_ms or 0.0)
        out["llm_abandoned"] += int(r.abandoned)
    return out


__all__ = ["REQUEST_TAG", "RequestRecord", "StreamReader", "totals"]
