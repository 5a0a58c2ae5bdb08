"""The flat ``[llm]`` / ``[describe]`` keys of logscan <= 0.x, moved to per-plugin tables.

Config files written before the per-plugin tables keep working for one release:
:func:`migrate` moves each old key into its new table (``[llm] base_url`` ->
``[llm.openai] base_url``) and returns one line per moved key, which
``config.py`` reports as ONE :class:`ConfigDeprecationWarning` per config
source. Delete this module (and its call in ``config.py``) with the old keys.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, MutableMapping
from typing import Any

from logscan.errors import ConfigError

#: Old flat ``[llm]`` key -> the backend table it moved to ("" = the configured embedded
#: backend's table, ``[llm.local]`` when the backend is not an embedded one).
LLM_MOVED: Mapping[str, str] = {
    "base_url": "openai",
    "model": "openai",
    "api_key_env": "openai",
    "timeout_s": "openai",
    "max_retries": "openai",
    "structured": "openai",
    "logprobs": "openai",
    "breaker_threshold": "openai",
    "model_path": "",
}

#: Old flat ``[describe]`` keys -> ``[describe.annotations]``; ``options`` went to the
#: configured describer's own table.
DESCRIBE_MOVED: tuple[str, ...] = ("topic", "tolerance_ms", "match", "labels", "json")


class ConfigDeprecationWarning(FutureWarning):
    """A config uses a key that moved; the message names the new key (shown by default)."""


class FlatLLMReaders:
    """Readers of the ``[llm.openai]`` options that were flat ``[llm]`` keys, for callers
    that have not moved to ``cfg.llm.plugin_options("openai")`` (mixed into ``LLMConfig``)."""

    def plugin_options(self, name: str | None = None) -> Any:
        raise NotImplementedError

    @property
    def base_url(self) -> str:
        return str(self.plugin_options("openai").base_url)

    @property
    def model(self) -> str:
        return str(self.plugin_options("openai").model)

    @property
    def api_key_env(self) -> str:
        return str(self.plugin_options("openai").api_key_env)

    @property
    def timeout_s(self) -> float:
        return float(self.plugin_options("openai").timeout_s)

    @property
    def max_retries(self) -> int:
        return int(self.plugin_options("openai").max_retries)


def _move(
    section: MutableMapping[str, Any], key: str, table: str, where: str, sect: str, moved: list[str]
) -> None:
    value = section.pop(key)
    target = section.setdefault(table, {})
    if not isinstance(target, MutableMapping):
        raise ConfigError(f"{where}: [{sect}.{table}] must be a table, got {target!r}")
    new_key = key
    if key in target and target[key] != value:
        raise ConfigError(
            f"{where}: [{sect}] {key} and [{sect}.{table}] {new_key} are both set; "
            f"keep [{sect}.{table}] {new_key} only"
        )
    target[new_key] = value
    moved.append(f"[{sect}] {key} is now [{sect}.{table}] {new_key}")


def migrate(
    data: MutableMapping[str, Any], where: str, takes: Callable[[str, str], bool], backend: str
) -> list[str]:
    """Move old flat keys of ``data`` (a parsed config, changed in place) into their tables.

    ``takes(backend, key)``: whether that backend's table has option ``key``
    (``model_path`` goes to the configured backend's table when it takes one, else
    to ``[llm.local]``); ``backend``: the configured backend, if ``data`` does not
    say. Returns one line per moved key.
    """
    moved: list[str] = []
    llm = data.get("llm")
    if isinstance(llm, MutableMapping):
        chosen = str(llm.get("backend", backend))
        for key, table in LLM_MOVED.items():
            if key in llm and not isinstance(llm[key], Mapping):
                table = table or (chosen if takes(chosen, key) else "local")
                _move(llm, key, table, where, "llm", moved)
    describe = data.get("describe")
    if isinstance(describe, MutableMapping):
        for key in DESCRIBE_MOVED:
            if key in describe:
                _move(describe, key, "annotations", where, "describe", moved)
        if "options" in describe:
            options = describe.pop("options")
            name = str(describe.get("describer", "annotations"))
            if not isinstance(options, Mapping):
                raise ConfigError(f"{where}: [describe.options] must be a table, got {options!r}")
            target = describe.setdefault(name, {})
            for key, value in options.items():
                if key in target and target[key] != value:
                    raise ConfigError(
                        f"{where}: [describe.options] {key} and [describe.{name}] {key} are both "
                        f"set; keep [describe.{name}] {key} only"
                    )
                target[key] = value
            moved.append(f"[describe.options] is now [describe.{name}]")
    return moved


def warn_moved(where: str, moved: list[str]) -> None:
    """ONE warning for every moved key of one config source."""
    if moved:
        warnings.warn(
            ConfigDeprecationWarning(
                f"{where}: deprecated config keys, still read in this release: {'; '.join(moved)}"
            ),
            stacklevel=3,
        )


__all__ = [
    "DESCRIBE_MOVED",
    "LLM_MOVED",
    "ConfigDeprecationWarning",
    "FlatLLMReaders",
    "migrate",
    "warn_moved",
]
