"""Plugin registries: a name maps to a class, loaded on first use.

A :class:`Registry` holds *lazy* entries (``"package.module:Class"``) beside
plain classes, so ``config.py`` can validate a name against every registry
without importing a plugin's module (and whatever heavy library it pulls in);
the class is imported only when a scan builds it. Adding a plugin is one line::

    BACKENDS.register("echo", "mypkg.echo:EchoBackend")   # or the class itself

:func:`parse_options` turns a plugin's TOML table (``[llm.openai]``) into the
plugin's own frozen options dataclass, with one-line errors naming the table,
the key and the valid keys.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping, MutableMapping
from dataclasses import MISSING, fields, is_dataclass
from typing import Any, Generic, TypeVar

from logscan.errors import ConfigError

T = TypeVar("T")


class UnknownPlugin(ConfigError, KeyError):
    """A name no registry entry has (a ``KeyError`` too, so ``Mapping.get`` works)."""

    __str__ = Exception.__str__


class Registry(MutableMapping[str, T], Generic[T]):
    """Names to plugins (``kind`` names them in errors); entries are loaded on first lookup."""

    def __init__(
        self,
        kind: str,
        entries: Mapping[str, T | str] | None = None,
        options: Mapping[str, str] | None = None,
    ) -> None:
        self.kind = kind
        self._entries: dict[str, T | str] = dict(entries or {})
        #: Per lazy entry, where its ``Options`` type lives (so a config can be checked
        #: without importing the plugin's module); the plugin's ``Options`` must be it.
        self._options: dict[str, str] = dict(options or {})

    # -- registration ----------------------------------------------------------------------
    def register(self, name: str, entry: T | str, options: str = "") -> T | str:
        """Add ``entry`` (a plugin, or ``"module:attr"`` to import on first use) as ``name``.

        ``options``: ``"module:attr"`` of the plugin's options type, for a lazy entry
        whose module is costly to import (default: the loaded class's ``Options``).
        """
        self._entries[name] = entry
        self._options.pop(name, None)
        if options:
            self._options[name] = options
        return entry

    def options_type(self, name: str) -> type:
        """The options type of ``name`` (its ``[section.name]`` table), importing as little as may be."""
        if name in self._options and isinstance(self._entries.get(name), str):
            loaded: type = self._load(name, self._options[name])
            return loaded
        return self[name].Options  # type: ignore[attr-defined]

    def plugin(self, name: str) -> Callable[[T], T]:
        """Class decorator form of :meth:`register`."""

        def deco(cls: T) -> T:
            self._entries[name] = cls
            return cls

        return deco

    # -- lookup ----------------------------------------------------------------------------
    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order; imports nothing."""
        return tuple(self._entries)

    def check(
        self, name: str, key: str, where: str = "config", extra: tuple[str, ...] = ()
    ) -> None:
        """Raise a :class:`ConfigError` naming ``key``, the bad ``name`` and the valid ones."""
        if name in self._entries or name in extra:
            return
        valid = ", ".join(repr(n) for n in (*extra, *self._entries))
        raise ConfigError(f"{where}: {key} = {name!r} is not a known {self.kind} (valid: {valid})")

    def __getitem__(self, name: str) -> T:
        try:
            entry = self._entries[name]
        except KeyError:
            valid = ", ".join(repr(n) for n in self._entries)
            raise UnknownPlugin(f"unknown {self.kind} {name!r} (valid: {valid})") from None
        if isinstance(entry, str):
            entry = self._load(name, entry)
            self._entries[name] = entry
        return entry

    def _load(self, name: str, path: str) -> Any:
        module, _, attr = path.partition(":")
        try:
            loaded = getattr(importlib.import_module(module), attr)
        except ImportError as err:
            raise ConfigError(
                f"{self.kind} {name!r}: cannot import {module!r}: {err} (an optional dependency?)"
            ) from err
        except AttributeError:
            raise ConfigError(f"{self.kind} {name!r}: {module!r} has no {attr!r}") from None
        return loaded

    def __setitem__(self, name: str, entry: T) -> None:
        self.register(name, entry)

    def __delitem__(self, name: str) -> None:
        del self._entries[name]
        self._options.pop(name, None)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {list(self._entries)})"


def option_names(options_type: type) -> tuple[str, ...]:
    """The keys an options dataclass accepts."""
    return tuple(f.name for f in fields(options_type))


def parse_options(options_type: type[T], table: Mapping[str, Any], where: str) -> T:
    """``table`` as an instance of the frozen dataclass ``options_type``.

    Unknown keys and wrong types are :class:`ConfigError`\\ s naming ``where``
    (e.g. ``'logscan.toml' [llm.openai]``), the key and the valid keys; the
    dataclass's ``__post_init__`` checks values (and raises ``ConfigError`` itself).
    TOML arrays become tuples.
    """
    if not is_dataclass(options_type):
        raise TypeError(f"{options_type!r} is not a dataclass")
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table, got {table!r}")
    known = {f.name: f for f in fields(options_type)}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(
                f"{where}: unknown setting {key!r} (valid: {', '.join(sorted(known))})"
            )
        default = known[key].default
        if default is not MISSING and default is not None and value is not None:
            if isinstance(default, bool) and not isinstance(value, bool):
                raise ConfigError(f"{where} {key}: must be true or false, got {value!r}")
            if (
                isinstance(default, (int, float))
                and not isinstance(default, bool)
                and (isinstance(value, bool) or not isinstance(value, (int, float)))
            ):
                raise ConfigError(f"{where} {key}: must be a number, got {value!r}")
            if isinstance(default, str) and not isinstance(value, str):
                raise ConfigError(f"{where} {key}: must be a string, got {value!r}")
        kwargs[key] = tuple(value) if isinstance(value, list) else value
    try:
        return options_type(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from err
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from err


def check_required(options: Any, what: str, table: str) -> None:
    """Raise a :class:`ConfigError` when an option ``type(options).required`` names is empty.

    ``what`` says who needs it (``"llm.backend = 'openai'"``), ``table`` where it is set.
    """
    missing = [k for k in getattr(type(options), "required", ()) if not getattr(options, k)]
    if missing:
        raise ConfigError(f"{what} needs {table} {' and '.join(missing)}")


__all__ = ["Registry", "UnknownPlugin", "check_required", "option_names", "parse_options"]
