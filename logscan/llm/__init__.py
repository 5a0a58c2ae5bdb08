"""The LLM monitor: prompts, backends, structured verdicts and caching.

``BACKENDS`` (:mod:`logscan.llm.registry`) maps a name to a backend class:
``openai`` (any OpenAI-compatible server), ``local`` (the embedded GGUF model
through transformers, no source build) and ``llamacpp`` (the same or a larger
GGUF through llama-cpp-python, an optional extra).
``backend_from_config(cfg.llm)`` builds the configured one (``None`` for
``backend = "none"``); ``Monitor(backend, profile=...).judge(descriptions)``
returns one :class:`~logscan.records.Verdict` per description.

Importing this package is light: the names below are loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from logscan._lazy import lazy_getattr
from logscan.errors import ConfigError
from logscan.llm.registry import BACKENDS, NO_BACKEND, backend_class, backend_from_config, uses_llm

if TYPE_CHECKING:
    from logscan.llm.base import LLMBackend, LLMRequest, LLMResponse
    from logscan.llm.llamacpp import LlamaCppBackend
    from logscan.llm.local import default_model_path
    from logscan.llm.monitor import NS_LLM, Monitor, MonitorStats
    from logscan.llm.openai_compat import OpenAIBackend
    from logscan.llm.parse import parse_answer
    from logscan.llm.prompts import PromptTemplates, load_templates
    from logscan.llm.transformers_local import TransformersBackend

    LocalBackend = TransformersBackend

_LAZY = {
    "LLMBackend": "logscan.llm.base",
    "LLMRequest": "logscan.llm.base",
    "LLMResponse": "logscan.llm.base",
    "LlamaCppBackend": "logscan.llm.llamacpp",
    "default_model_path": "logscan.llm.local",
    "NS_LLM": "logscan.llm.monitor",
    "Monitor": "logscan.llm.monitor",
    "MonitorStats": "logscan.llm.monitor",
    "OpenAIBackend": "logscan.llm.openai_compat",
    "parse_answer": "logscan.llm.parse",
    "PromptTemplates": "logscan.llm.prompts",
    "load_templates": "logscan.llm.prompts",
    "TransformersBackend": "logscan.llm.transformers_local",
    #: The default embedded backend (``llm.backend = "local"``).
    "LocalBackend": "logscan.llm.transformers_local:TransformersBackend",
}


__getattr__ = lazy_getattr(__name__, globals(), _LAZY)


def make_backend(name: str, **options: Any) -> LLMBackend:
    """Build the backend registered as ``name`` from constructor keyword options.

    For code and tests that build a backend by hand; a scan goes through
    :func:`backend_from_config` (the ``[llm.<name>]`` table, validated).
    """
    cls = BACKENDS[name]
    try:
        backend: LLMBackend = cls(**options)
    except TypeError as err:
        raise ConfigError(f"LLM backend {name!r}: bad options {sorted(options)}: {err}") from err
    return backend


__all__ = [
    "BACKENDS",
    "NO_BACKEND",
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
    "backend_class",
    "backend_from_config",
    "default_model_path",
    "load_templates",
    "make_backend",
    "parse_answer",
    "uses_llm",
]
