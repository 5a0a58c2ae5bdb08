"""The LLM backend contract: one chat request in, one answer (and maybe a label probability) out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable


@dataclass(frozen=True, slots=True)
class LLMRequest:
    """One monitor query.

    ``json_schema``: ask for structured output where the backend can;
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


@dataclass(frozen=True, slots=True)
class LLMResponse:
    """A backend's answer: the text, and P(anomaly) from logprobs when it had them."""

    text: str
    p_anomaly: float | None = None
    model: str = ""
    structured: bool = False
    usage: Mapping[str, int] = field(default_factory=dict)


@runtime_checkable
class LLMBackend(Protocol):
    """An LLM the monitor can query; ``complete`` raises :class:`LLMError` after retries."""

    name: ClassVar[str]
    model: str

    @property
    def fingerprint(self) -> Mapping[str, Any]:
        """Everything besides the prompt the answers depend on (a cache key part)."""
        ...

    async def complete(self, request: LLMRequest) -> LLMResponse: ...

    async def aclose(self) -> None: ...


__all__ = ["LLMBackend", "LLMRequest", "LLMResponse"]
