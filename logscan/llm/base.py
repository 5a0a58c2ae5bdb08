"""The LLM backend contract: one chat request in, one answer (and maybe a label probability) out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from logscan.errors import LLMError
from logscan.llm.breaker import CircuitBreaker
from logscan.llm.capabilities import Capabilities

if TYPE_CHECKING:
    from logscan.sections import LLMConfig


@dataclass(frozen=True, slots=True)
class LLMRequest:
    """One monitor query.

    ``json_schema``: ask for structured output where the backend can;
    ``mode``: the structured-output mode the messages were rendered for
    (``json_schema``, ``json_object_schema``, ``json_object``, ``text``; empty: decided by
    the backend);
    ``score_prefix`` / ``labels``: the overall-label line and its (anomaly, normal)
    words, for backends that score the label token directly.
    """

    messages: Sequence[Mapping[str, str]]
    temperature: float = 0.0
    max_tokens: int = 1024
    seed: int | None = None
    json_schema: Mapping[str, Any] | None = None
    logprobs: bool = False
    score_prefix: str = ""
    labels: tuple[str, str] = ("Anomaly", "Normal")
    mode: str = ""


@dataclass(frozen=True, slots=True)
class LLMResponse:
    """A backend's answer: the text, and P(anomaly) from logprobs when it had them.

    ``attempts``: requests sent for this answer (1 + retries + format fallbacks),
    ``retries``: how many of them were retries of a transient fault.
    """

    text: str
    p_anomaly: float | None = None
    model: str = ""
    structured: bool = False
    usage: Mapping[str, int] = field(default_factory=dict)
    attempts: int = 1
    retries: int = 0


class RequestFailed(LLMError):
    """A request failed for good; ``kind`` classifies it, ``attempts`` were sent."""

    def __init__(
        self, message: str, *, kind: str = "error", attempts: int = 1, retries: int = 0
    ) -> None:
        super().__init__(message)
        self.kind = kind
        self.attempts = attempts
        self.retries = retries


class FormatRefused(LLMError):
    """The server refused the structured-output mode the request was rendered for.

    The backend has already moved to ``mode`` (the next one down); the caller
    renders the prompt again for it and resends.
    """

    def __init__(self, message: str, *, mode: str, attempts: int = 1, retries: int = 0) -> None:
        super().__init__(message)
        self.mode = mode
        self.attempts = attempts
        self.retries = retries


class BreakerOpen(LLMError):
    """The endpoint's circuit breaker is open: the request was not sent."""

    def __init__(self, endpoint: str, cause: str) -> None:
        super().__init__(f"{endpoint}: {cause}")
        self.endpoint = endpoint
        self.cause = cause


@runtime_checkable
class LLMBackend(Protocol):
    """An LLM the monitor can query; ``complete`` raises :class:`LLMError` after retries.

    A backend says what it is in class variables, so the scan never compares
    backend names: ``remote`` (it talks to a server: a cluster rate-limits it
    globally, through ``llm/limited.py``), ``embedded`` (it runs a model in this
    process: slow per query, so the cascade is on by default, and each worker
    loads its own), ``scores_labels`` (it can score the overall-label words
    itself, from ``LLMRequest.score_prefix``), ``supports_prefix_cache`` (it
    keeps the model state of the shared prompt prefix between queries).
    ``Options`` is the frozen dataclass of its ``[llm.<name>]`` table and
    ``model_option`` the key of that table ``--llm-model`` sets;
    ``from_config`` builds it from the ``[llm]`` section.
    """

    name: ClassVar[str]
    remote: ClassVar[bool]
    embedded: ClassVar[bool]
    scores_labels: ClassVar[bool]
    supports_prefix_cache: ClassVar[bool]
    model_option: ClassVar[str]
    Options: ClassVar[type]
    #: (module, install hint) of each optional package it needs; ``from_config`` checks them.
    requires: ClassVar[tuple[tuple[str, str], ...]]
    model: str

    @classmethod
    def from_config(cls, section: LLMConfig) -> LLMBackend:
        """The backend ``section`` (``[llm]`` with its ``[llm.<name>]`` table) describes."""
        ...

    @property
    def fingerprint(self) -> Mapping[str, Any]:
        """Everything besides the prompt the answers depend on (a cache key part)."""
        ...

    async def complete(self, request: LLMRequest) -> LLMResponse: ...

    async def aclose(self) -> None: ...


@runtime_checkable
class NegotiatingBackend(LLMBackend, Protocol):
    """A server backend that learns its endpoint's capabilities and has a circuit breaker.

    ``structured`` / ``logprobs_setting``: what the config asks for (``auto``
    lets the backend choose); ``capabilities``: what it uses now;
    ``capabilities_known``: learned (from a response, a refusal, the cache);
    ``adopt`` installs remembered capabilities.
    """

    endpoint: str
    structured: str
    logprobs_setting: bool | None
    breaker: CircuitBreaker
    warnings: list[str]
    #: every request sent, with its tokens and times (``logscan.llm.streaming.RequestRecord``)
    records: list[Any]

    @property
    def capabilities(self) -> Capabilities: ...

    @property
    def capabilities_known(self) -> bool: ...

    def adopt(self, caps: Capabilities) -> None: ...

    def slot(self) -> Any:
        """An async context manager: a lease of the endpoint's concurrency."""
        ...

    def concurrency(self) -> dict[str, Any]:
        """The concurrency used and how it was found."""
        ...

    def asks_logprobs(self, request: LLMRequest | None = None) -> bool:
        """Whether the next request asks for logprobs (part of an answer's cache key)."""
        ...


__all__ = [
    "BreakerOpen",
    "FormatRefused",
    "LLMBackend",
    "LLMRequest",
    "LLMResponse",
    "NegotiatingBackend",
    "RequestFailed",
]
