"""The LLM monitor: prompts, backends, structured verdicts and caching.

``BACKENDS`` maps a name to a backend class; ``make_backend(name, **config)``
builds one: ``openai`` (any OpenAI-compatible server), ``local`` (the embedded
GGUF model through transformers, no source build) and ``llamacpp`` (the same
or a larger GGUF through llama-cpp-python, an optional extra). ``Monitor(backend, profile=...).judge(descriptions)`` returns one
:class:`~logscan.records.Verdict` per description.
"""

from __future__ import annotations

from typing import Any

from logscan.errors import ConfigError
from logscan.llm.base import LLMBackend, LLMRequest, LLMResponse
from logscan.llm.llamacpp import LlamaCppBackend
from logscan.llm.local import default_model_path
from logscan.llm.monitor import NS_LLM, Monitor, MonitorStats
from logscan.llm.openai_compat import OpenAIBackend
from logscan.llm.parse import parse_answer
from logscan.llm.prompts import PromptTemplates, load_templates
from logscan.llm.transformers_local import TransformersBackend

#: The default embedded backend (``llm.backend = "local"``).
LocalBackend = TransformersBackend

BACKENDS: dict[str, type[Any]] = {
    OpenAIBackend.name: OpenAIBackend,
    TransformersBackend.name: TransformersBackend,
    LlamaCppBackend.name: LlamaCppBackend,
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
    "LlamaCppBackend",
    "LocalBackend",
    "Monitor",
    "MonitorStats",
    "OpenAIBackend",
    "PromptTemplates",
    "TransformersBackend",
    "default_model_path",
    "load_templates",
    "make_backend",
    "parse_answer",
]
