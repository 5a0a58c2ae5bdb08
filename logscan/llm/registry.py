"""``BACKENDS``: the LLM backend registry, and :func:`backend_from_config`.

Entries are lazy (``"module:Class"``): naming a backend in a config imports
nothing until a scan builds it. A backend class declares what it is
(``remote``, ``embedded``, ``scores_labels``, ``supports_prefix_cache``; see
:class:`~logscan.llm.base.LLMBackend`), its ``[llm.<name>]`` table type
(``Options``) and ``from_config``. Adding one is one line::

    BACKENDS.register("echo", "mypkg.echo:EchoBackend")
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan.registry import Registry
from logscan.sections import NO_BACKEND

if TYPE_CHECKING:
    from logscan.llm.base import LLMBackend
    from logscan.sections import LLMConfig

BACKENDS: Registry[type[LLMBackend]] = Registry(
    "LLM backend",
    {
        "openai": "logscan.llm.openai_compat:OpenAIBackend",
        "local": "logscan.llm.transformers_local:TransformersBackend",
        "llamacpp": "logscan.llm.llamacpp:LlamaCppBackend",
    },
    options={
        "openai": "logscan.llm.options:OpenAIOptions",
        "local": "logscan.llm.options:LocalOptions",
        "llamacpp": "logscan.llm.options:LlamaCppOptions",
    },
)


def uses_llm(llm: LLMConfig) -> bool:
    """Whether ``[llm]`` asks for an LLM judge at all (``backend`` is not ``"none"``)."""
    return llm.backend != NO_BACKEND


def backend_class(llm: LLMConfig) -> type[LLMBackend] | None:
    """The class of the configured backend (``None`` for ``backend = "none"``)."""
    return BACKENDS[llm.backend] if uses_llm(llm) else None


def backend_from_config(llm: LLMConfig) -> LLMBackend | None:
    """The backend ``[llm]`` asks for, built by its class (``None`` for ``backend = "none"``).

    Raises :class:`~logscan.errors.ConfigError` (one line: the backend and the
    cause) when it cannot be built: an unknown name, a missing optional
    dependency or model file, a bad ``[llm.<name>]`` option.
    """
    cls = backend_class(llm)
    return None if cls is None else cls.from_config(llm)


__all__ = ["BACKENDS", "NO_BACKEND", "backend_class", "backend_from_config", "uses_llm"]
