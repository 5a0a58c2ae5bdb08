"""The ``openai`` backend: any OpenAI-compatible chat server over ``httpx``.

Works with OpenAI, vLLM, Ollama, llama.cpp's servers and LM Studio. Async with a
pooled client and a concurrency limit; retries 408/429/5xx, timeouts, broken
connections and malformed bodies with exponential backoff and jitter,
honouring ``Retry-After``. It learns what the server accepts (see
:mod:`logscan.llm.capabilities`): a refusal of ``response_format`` or
``logprobs`` -- whatever its status code, as long as the body names the field --
moves it to the next mode instead of being retried. A circuit breaker
(:mod:`logscan.llm.breaker`) stops it asking an endpoint that cannot answer.

The API key is optional (local servers need none): it is read from the
environment variable *named* by ``api_key_env`` when a request is sent and kept
nowhere else; without it no ``Authorization`` header is sent.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar

from logscan.errors import ConfigError
from logscan.llm.base import BreakerOpen, FormatRefused, LLMRequest, LLMResponse, RequestFailed
from logscan.llm.breaker import FATAL_KINDS
from logscan.llm.capabilities import MODES, Capabilities
from logscan.llm.http_faults import (
    RETRY_STATUS,
    Fatal,
    HTTPStats,
    Refused,
    Retryable,
    is_local_url,
    retry_after_s,
)
from logscan.llm.label_scoring import METHODS as SCORING_METHODS
from logscan.llm.label_scoring import LabelScore, probe_scoring, score_label
from logscan.llm.options import OpenAIOptions
from logscan.llm.parse import stream_probability
from logscan.llm.transport import HTTPTransport

if TYPE_CHECKING:
    from logscan.sections import LLMConfig

log = logging.getLogger("logscan.llm")

STRUCTURED_SETTINGS = ("auto", *MODES)


def _normalise_structured(value: bool | str) -> str:
    if value is True:
        return "auto"
    if value is False:
        return "text"
    if value not in STRUCTURED_SETTINGS:
        raise ConfigError(
            f"openai backend: structured must be one of {list(STRUCTURED_SETTINGS)}, got {value!r}"
        )
    return str(value)


class OpenAIBackend:
    """Chat completions against ``{base_url}/chat/completions``."""

    name: ClassVar[str] = "openai"
    #: Capabilities (see LLMBackend): a server a cluster must rate-limit globally.
    remote: ClassVar[bool] = True
    embedded: ClassVar[bool] = False
    scores_labels: ClassVar[bool] = False
    supports_prefix_cache: ClassVar[bool] = False
    #: ``--llm-model`` sets ``[llm.openai] model``.
    model_option: ClassVar[str] = "model"
    Options: ClassVar[type[OpenAIOptions]] = OpenAIOptions
    requires: ClassVar[tuple[tuple[str, str], ...]] = ()  # httpx is a logscan dependency

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000/v1",
        model: str = "",
        api_key_env: str | None = None,
        timeout_s: float = 60.0,
        max_retries: int = 4,
        concurrency: int = 8,
        structured: bool | str = "auto",
        logprobs: bool | None = None,
        backoff_s: float = 0.5,
        backoff_max_s: float = 30.0,
        retry_after_max_s: float = 120.0,
        breaker_threshold: int = 3,
        scoring: str = "auto",
        adaptive: bool = True,
        stream: bool = True,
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
        #: session, headers, send, retry and breaker, shared by chat and label scoring
        self.transport = HTTPTransport(
            base_url,
            api_key_env,
            timeout_s=timeout_s,
            max_retries=max_retries,
            concurrency=concurrency,
            backoff_s=backoff_s,
            backoff_max_s=backoff_max_s,
            retry_after_max_s=retry_after_max_s,
            breaker_threshold=breaker_threshold,
            adaptive=adaptive,
        )
        #: stream answers (``stream: true``) until the server refuses it
        self.stream = bool(stream)
        self.base_url = self.endpoint = self.transport.base_url
        self.model = model
        self.api_key_env = self.transport.api_key_env
        self.structured = _normalise_structured(structured)
        self.logprobs_setting = logprobs
        if scoring not in ("auto", "none", *SCORING_METHODS):
            raise ConfigError(
                f"openai backend: scoring must be auto, none or one of {list(SCORING_METHODS)}, got {scoring!r}"
            )
        #: how the label is scored from logprobs: "auto" probes (label_scoring), else forced
        self.scoring = scoring
        #: the transport's counters and breaker (the monitor and the scan summary read them)
        self.stats: HTTPStats = self.transport.stats
        self.breaker = self.transport.breaker
        #: every request sent, with its tokens and times (the transport's)
        self.records = self.transport.records
        forced = self.structured != "auto"
        self._caps = Capabilities(
            mode=self.structured if forced else "json_schema",  # type: ignore[arg-type]
            logprobs=logprobs,
            scoring=None if scoring == "auto" else scoring,
            source="config" if forced and logprobs is not None else "default",
        )
        self._known = forced and logprobs is not None
        self.warnings: list[str] = []
        if not is_local_url(self.base_url) and not self.transport.has_key():
            msg = (
                f"LLM endpoint {self.base_url!r} is not a loopback or private address and no API key "
                + (
                    f"is set (environment variable {self.api_key_env!r} is empty)"
                    if self.api_key_env
                    else "variable is configured (llm.api_key_env)"
                )
                + ": requests go out without an Authorization header"
            )
            self.warnings.append(msg)  # surfaced once, by the scan summary (or the caller)
            log.info("%s", msg)

    @classmethod
    def from_config(cls, section: LLMConfig, **extra: Any) -> OpenAIBackend:
        """The backend a scan's ``[llm]`` section (and its ``[llm.openai]`` table) describes."""
        opts: OpenAIOptions = section.plugin_options(cls.name)
        return cls(
            base_url=opts.base_url,
            model=opts.model,
            api_key_env=opts.api_key_env or None,
            timeout_s=opts.timeout_s,
            max_retries=opts.max_retries,
            concurrency=section.concurrency,
            structured=opts.structured,
            logprobs=opts.logprobs,
            breaker_threshold=opts.breaker_threshold,
            adaptive=opts.adaptive,
            stream=opts.stream,
            **extra,
        )

    def __repr__(self) -> str:
        return f"OpenAIBackend(base_url={self.base_url!r}, model={self.model!r}, api_key_env={self.api_key_env!r})"

    @property
    def fingerprint(self) -> Mapping[str, Any]:
        return {"base_url": self.base_url, "model": self.model}

    # -- capabilities ---------------------------------------------------------
    @property
    def capabilities(self) -> Capabilities:
        cap = self.transport.limit.hard_ceiling
        return self._caps if cap is None else replace(self._caps, ceiling=cap)

    @property
    def capabilities_known(self) -> bool:
        return self._known

    def adopt(self, caps: Capabilities) -> None:
        """Use remembered capabilities (the config's explicit settings still win)."""
        if self.structured != "auto":
            caps = replace(caps, mode=self.structured)  # type: ignore[arg-type]
        if self.logprobs_setting is not None:
            caps = replace(caps, logprobs=self.logprobs_setting)
        if self.scoring != "auto":
            caps = replace(caps, scoring=self.scoring)
        if caps.ceiling is not None:
            self.transport.limit.remember_ceiling(caps.ceiling)
        self._caps = caps
        self._known = True

    async def ensure_scoring(self) -> str:
        """How labels are scored here (probed once, see :mod:`~logscan.llm.label_scoring`)."""
        caps = self._caps
        if caps.scoring is not None:
            return caps.scoring
        if caps.logprobs is False or self.logprobs_setting is False:
            self._caps = caps.with_note(
                "label scoring: the server returns no logprobs", scoring="none"
            )
        else:
            method, notes = await probe_scoring(self.transport, self.model)
            for note in notes:
                caps = caps.with_note(f"label scoring probe: {note}")
            self._caps = replace(caps, scoring=method)
            log.info("%s: label scoring by %s", self.endpoint, method)
        return self._caps.scoring or "none"

    async def score(
        self, messages: Sequence[Mapping[str, str]], prefill: str, labels: tuple[str, str]
    ) -> LabelScore:
        """P(anomaly) of the token after ``prefill`` (the method must be known and not ``none``)."""
        method = self._caps.scoring or "none"
        if method == "none":
            return LabelScore(None, method, error="label scoring is not available here")
        return await score_label(self.transport, self.model, method, messages, prefill, labels)

    def asks_logprobs(self, request: LLMRequest | None = None) -> bool:
        if request is not None and request.logprobs:
            return True
        if self.logprobs_setting is not None:
            return self.logprobs_setting
        return self._caps.logprobs is not False

    # -- connection (the transport's) ----------------------------------------
    def slot(self) -> Any:
        """A lease of the endpoint's concurrency for several requests in a row (the monitor
        holds one per description: its answer, retries and label scoring)."""
        return self.transport.slot()

    def concurrency(self) -> dict[str, Any]:
        """The concurrency used and how it was found (``AdaptiveLimit.summary``)."""
        return self.transport.limit.summary()

    async def aclose(self) -> None:
        """Close the pooled client of the running loop (a new one opens on the next request)."""
        await self.transport.aclose()

    def redact(self, text: str) -> str:
        """``text`` with the API key (a server may echo it) replaced by ``***``."""
        return self.transport.redact(text)

    def has_key(self) -> bool:
        """Whether the key variable is set (the key itself is never returned)."""
        return self.transport.has_key()

    def body(self, req: LLMRequest, mode: str, logprobs: bool) -> dict[str, Any]:
        """The JSON body of one chat request in ``mode``."""
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [dict(m) for m in req.messages],
            "temperature": req.temperature,
            "max_tokens": req.max_tokens,
        }
        if req.seed is not None:
            body["seed"] = req.seed
        if req.json_schema is not None and mode == "json_schema":
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "verdict", "schema": dict(req.json_schema), "strict": True},
            }
        elif req.json_schema is not None and mode == "json_object_schema":
            body["response_format"] = {"type": "json_object", "schema": dict(req.json_schema)}
        elif req.json_schema is not None and mode == "json_object":
            body["response_format"] = {"type": "json_object"}
        if logprobs:
            body["logprobs"] = True
            body["top_logprobs"] = 5
        return body

    # -- requests -----------------------------------------------------------
    async def complete(self, request: LLMRequest) -> LLMResponse:
        """POST one chat completion (see :meth:`complete_n`)."""
        return (await self.complete_n(request, 1))[0]

    async def complete_n(self, request: LLMRequest, n: int = 1) -> list[LLMResponse]:
        """POST one chat completion, retrying transient faults; :class:`LLMError` at the end.

        With ``n`` > 1 it asks for ``n`` choices in one request where the server
        honours ``n`` (learned from the first such request or its refusal); the
        list may then hold fewer than ``n`` answers (the caller asks for the
        rest separately). ``attempts`` and ``retries`` are on the first answer.

        Raises :class:`BreakerOpen` without sending when the breaker is open, and
        :class:`FormatRefused` when the mode ``request.mode`` was rendered for is
        refused (or was given up meanwhile); a request without ``mode`` is resent
        in the next mode with the same messages.
        """
        transport = self.transport
        url = transport.url("chat/completions")
        last, last_kind = "", "error"
        attempts = retry = 0
        while True:
            if self.breaker.is_open:
                self.stats.skipped += 1
                raise BreakerOpen(self.endpoint, self.breaker.cause)
            mode = self._caps.mode if request.json_schema is not None else "text"
            if request.mode and request.mode != mode:
                raise FormatRefused(
                    f"{self.endpoint}: {request.mode} is not used any more; now {mode}",
                    mode=mode,
                    attempts=attempts,
                    retries=retry,
                )
            body = self.body(request, mode, self.asks_logprobs(request))
            if n > 1 and self._caps.n is not False:
                body["n"] = n
            stream = self.stream and "n" not in body
            if stream:
                body["stream"] = True
                body["stream_options"] = {"include_usage": True}
            try:
                async with transport.slot():
                    if self.breaker.is_open:
                        continue
                    attempts += 1
                    resps, had_logprobs = await self._post_chat(url, body, stream)
            except Refused as err:
                if err.field == "stream":
                    self.stream = False
                    log.info(
                        "%s: streaming refused (%s); answers come whole", self.endpoint, err.cause
                    )
                    continue
                if err.field == "n":
                    self._caps = self._caps.with_note(f"n refused: {err.cause}", n=False)
                    continue
                if err.field == "logprobs" and self.logprobs_setting is not True:
                    self._caps = self._caps.with_note(
                        f"logprobs refused: {err.cause}", logprobs=False
                    )
                    continue
                if (
                    err.field == "response_format"
                    and self.structured == "auto"
                    and (down := self._caps.downgraded(err.cause)) is not None
                ):
                    self._caps = down
                    log.info("%s: %s; using %s", self.endpoint, down.notes[-1], down.mode)
                    if request.mode:
                        raise FormatRefused(
                            f"{self.endpoint}: {mode} refused",
                            mode=down.mode,
                            attempts=attempts,
                            retries=retry,
                        ) from None
                    continue
                last, last_kind = f"{err.field} refused: {err.cause}", "format"
                self.breaker.failure("format", last)
                break
            except Fatal as err:
                last, last_kind = err.cause, err.kind
                self.breaker.failure(err.kind, err.cause)
                break
            except Retryable as err:
                last, last_kind = err.cause, err.kind
                if err.kind == "connect":  # nothing listens: deterministic, counted per attempt
                    self.breaker.failure("connect", err.cause)
                if retry >= transport.max_retries or self.breaker.is_open:
                    if err.kind != "connect":
                        self.breaker.failure(err.kind, f"{err.cause} (after {attempts} attempts)")
                    break
                delay = transport.retry_delay(retry, err.wait_s)
                retry += 1
                self.stats.retries += 1
                await asyncio.sleep(delay)
            else:
                self.breaker.success()
                self._learn(body, had_logprobs, len(resps))
                first = replace(resps[0], attempts=attempts, retries=retry)
                return [first, *(replace(r, attempts=0) for r in resps[1:n])]
        self.stats.failures += 1
        suffix = f" (after {attempts} attempts)" if last_kind not in FATAL_KINDS else ""
        raise RequestFailed(
            f"{url!r}: {last}{suffix}", kind=last_kind, attempts=attempts, retries=retry
        )

    async def _post_chat(
        self, url: str, body: dict[str, Any], stream: bool = False
    ) -> tuple[list[LLMResponse], bool]:
        """POST one chat body: its choices as responses (several with ``n``), and whether logprobs came.

        Raises :class:`Refused`, :class:`Fatal` or :class:`Retryable` for what went wrong.
        """
        data = await self.transport.request(url, body, stream=stream)
        try:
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
                    model=str(data.get("model") or self.model),
                    structured="response_format" in body,
                    usage=usage,
                )
            )
        return out, had_logprobs

    def _learn(self, body: Mapping[str, Any], had_logprobs: bool, choices: int = 1) -> None:
        caps = self._caps
        if "n" in body and caps.n is None:
            caps = replace(caps, n=choices >= int(body["n"]))
            if not caps.n:
                caps = caps.with_note(f"n = {body['n']} answered with {choices} choice(s)")
        if body.get("logprobs") and caps.logprobs is None:
            caps = replace(caps, logprobs=had_logprobs)
            if not had_logprobs:
                caps = caps.with_note("logprobs asked for but not returned")
        if not self._known:
            source = caps.source if caps.source != "default" else "response"
            caps = replace(caps, source=source, learned_at=time.time())
            self._known = True
        self._caps = caps


__all__ = [
    "RETRY_STATUS",
    "STRUCTURED_SETTINGS",
    "HTTPStats",
    "OpenAIBackend",
    "is_local_url",
    "retry_after_s",
]
