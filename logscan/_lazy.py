"""Lazy package attributes: names a package lists but loads on first use (PEP 562).

A package sets ``__getattr__ = lazy_getattr(__name__, globals(), {name: "module[:attr]"})``
so that importing it stays light: ``logscan --help`` or a rescan that reuses every
log never imports the readers, OpenCV, rerun or torch behind those names.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_getattr(
    package: str, namespace: dict[str, Any], names: Mapping[str, str]
) -> Callable[[str], Any]:
    """A module ``__getattr__`` that imports ``names[name]`` (``"module"`` or
    ``"module:attr"``) on first access and keeps the value in ``namespace``."""

    def __getattr__(name: str) -> Any:
        try:
            module, _, attr = names[name].partition(":")
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), attr or name)
        namespace[name] = value
        return value

    return __getattr__


__all__ = ["lazy_getattr"]
