"""The LLM monitor: prompts, backends, structured verdicts and caching.

``BACKENDS`` maps a name to a backend class; ``make_backend(name, **config)``
builds one. ``Monitor(backend, profile=...).judge(descriptions)`` returns one
:class:`~logscan.records.Verdict` per description.
"""

from __future__ import annotations

from typing import Any

from logscan.errors import ConfigError
from logscan.llm.base import LLMBackend, LLMRequest, LLMResponse
from logscan.llm.local import LocalBackend, default_model_path
from logscan.llm.monitor import NS_LLM, Monitor, MonitorStats
from logscan.llm.openai_compat import OpenAIBackend
from logscan.llm.parse import parse_answer
from logscan.llm.prompts import PromptTemplates, load_templates

BACKENDS: dict[str, type[Any]] = {
    OpenAIBackend.name: OpenAIBackend,
    LocalBackend.name: LocalBackend,
}


def make_backend(name: str, **config: Any) -> LLMBackend:
    """Build the backend registered as ``name`` from its config options."""
    try:
        cls = BACKENDS[name]
    except KeyError:
        raise ConfigError(
            f"unknown LLM backend {name!r}; choose one of {sorted(BACKENDS)}"
        ) from None
    try:
        backend: LLMBackend = cls(**config)
    except TypeError as err:
        raise ConfigError(f"LLM backend {name!r}: bad options {sorted(config)}: {err}") from err
    return backend


__all__ = [
    "BACKENDS",
    "NS_LLM",
    "LLMBackend",
    "LLMRequest",
    "LLMResponse",
    "LocalBackend",
    "Monitor",
    "MonitorStats",
    "OpenAIBackend",
    "PromptTemplates",
    "default_model_path",
    "load_templates",
    "make_backend",
    "parse_answer",
]
