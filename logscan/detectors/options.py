"""A detector's options: the frozen ``Options`` dataclass made from its ``__init__``, and the
checks its values go through (one ``DetectorError`` line naming the option and the range).
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

from logscan.errors import DetectorError


def check_quantile(value: Any, what: str) -> float:
    """``value`` as a float strictly between 0 and 1, else DetectorError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < 1.0:
        raise DetectorError(f"{what} must be a number with 0 < q < 1, got {value!r}")
    return float(value)


def check_number(
    value: Any, what: str, interval: tuple[str, float, float, str] | None = None
) -> float:
    """``value`` as a float, in ``interval`` where given (``("(", 0, 0.5, "]")``: brackets
    as written), else DetectorError naming ``what`` and the interval."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float))
    where = ""
    if interval is not None:
        left, lo, hi, right = interval
        where = f" in {left}{lo:g}, {hi:g}{right}"
        if ok:
            ok = (lo < value if left == "(" else lo <= value) and (
                value < hi if right == ")" else value <= hi
            )
    if not ok:
        raise DetectorError(f"{what} must be a number{where}, got {value!r}")
    return float(value)


def check_fraction(value: Any, what: str) -> float:
    """A calibration share in (0, 0.5] (a larger one would leave less to fit on than to test)."""
    return check_number(value, what, ("(", 0, 0.5, "]"))


def options_type(cls: type) -> type:
    """A frozen dataclass of the keyword options ``cls.__init__`` takes, with its defaults."""
    params = inspect.signature(cls).parameters.values()
    spec = [
        (p.name, Any, dataclasses.field(default=p.default))
        if p.default is not inspect.Parameter.empty
        else (p.name, Any)
        for p in params
        if p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    ]
    options = dataclasses.make_dataclass(f"{cls.__name__}Options", spec, frozen=True)
    options.__module__ = cls.__module__
    return options


__all__ = ["check_fraction", "check_number", "check_quantile", "options_type"]
