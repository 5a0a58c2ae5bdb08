"""The LLM budget: how many requests (or how long) a scan may spend on the LLM, and who goes first.

``--llm-budget 200`` allows 200 requests (answers, retries and label scoring
alike), ``--llm-budget 20m`` twenty minutes of the LLM stage (``s``, ``m``,
``h``; ``1h30m``). The frames are asked most uncertain first
(:func:`uncertainty`): those whose fast-detector scores lie nearest a
threshold, then the flagged ones, then the rest. :class:`BudgetMeter` is what
the monitor asks before it sends a description: a description it starts is
finished (its retries and label scoring included), so a request budget can be
passed by those; a time budget stops new descriptions once it is spent, and
what is in flight then is waited for, never abandoned.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from logscan.errors import ConfigError

_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0}
_PART = re.compile(r"(\d+(?:\.\d+)?)([smh])")
#: A frame whose nearest score is within this share of its threshold is "near" it.
NEAR = 0.25


@dataclass(frozen=True)
class Budget:
    """A request count or a time span (exactly one is set)."""

    requests: int | None = None
    seconds: float | None = None

    @classmethod
    def parse(cls, value: Any) -> Budget | None:
        """``None`` for no budget ("" or ``None``); ConfigError naming the value when it is bad."""
        if value is None or (isinstance(value, str) and not value.strip()):
            return None
        if isinstance(value, int) and not isinstance(value, bool):
            text = str(value)
        elif isinstance(value, str):
            text = value.strip().lower().replace(" ", "")
        else:
            raise ConfigError(
                f"llm.budget must be a request count or a time like '20m', got {value!r}"
            )
        if text.isdigit():
            return cls(requests=int(text))
        parts = _PART.findall(text)
        if not parts or "".join(n + u for n, u in parts) != text:
            raise ConfigError(
                f"llm.budget must be a request count (200) or a time (90s, 20m, 1h30m), got {value!r}"
            )
        return cls(seconds=sum(float(n) * _UNITS[u] for n, u in parts))

    def __str__(self) -> str:
        if self.requests is not None:
            return f"{self.requests} requests"
        s = float(self.seconds or 0.0)
        return f"{s / 60:g} min" if s >= 60 else f"{s:g} s"


@dataclass
class BudgetMeter:
    """What a budget has left; :meth:`take` before a description is sent, :meth:`done` after."""

    budget: Budget
    clock: Callable[[], float] = time.monotonic
    spent: int = 0
    reserved: int = 0
    asked: int = 0
    refused: int = 0
    started: float | None = None
    stopped: float | None = None
    _elapsed: float = field(default=0.0, repr=False)

    def elapsed_s(self) -> float:
        if self.started is None:
            return self._elapsed
        return self._elapsed + self.clock() - self.started

    def take(self) -> bool:
        """Whether one more description may be sent (it reserves one request)."""
        if self.started is None:
            self.started = self.clock()
        b = self.budget
        if (b.requests is not None and self.spent + self.reserved >= b.requests) or (
            b.seconds is not None and self.elapsed_s() >= b.seconds
        ):
            self.refused += 1
            return False
        self.reserved += 1
        self.asked += 1
        return True

    def done(self, requests: int) -> None:
        """A description taken is finished; it sent ``requests``."""
        self.reserved = max(0, self.reserved - 1)
        self.spent += max(0, int(requests))

    def pause(self) -> None:
        """The LLM stage is idle (a time budget counts the LLM's time, not the scan's)."""
        if self.started is not None:
            self._elapsed += self.clock() - self.started
            self.started = None

    @property
    def reason(self) -> str:
        return f"the LLM budget ({self.budget}) was spent"

    def summary(self) -> dict[str, Any]:
        return {
            "budget": str(self.budget),
            "requests": self.budget.requests,
            "seconds": self.budget.seconds,
            "requests_spent": self.spent,
            "seconds_spent": round(self.elapsed_s(), 3),
            "descriptions_asked": self.asked,
            "descriptions_not_asked": self.refused,
        }


def uncertainty(
    scores: Mapping[str, float], thresholds: Mapping[str, float], near: float = NEAR
) -> tuple[int, float]:
    """How uncertain the fast detectors are about a frame: ``(tier, distance)``, lowest first.

    ``distance`` is the smallest relative distance of a score to its detector's
    threshold (``|score - t| / |t|``); tier 0: within ``near`` of a threshold,
    1: flagged (a score past its threshold), 2: the rest. A frame no detector
    scored is tier 0 at distance 0: only the LLM can judge it.
    """
    dists: list[float] = []
    flagged = False
    for name, s in scores.items():
        t = thresholds.get(name)
        if t is None or s is None or math.isnan(s):
            continue
        dists.append(abs(s - t) / max(abs(t), 1e-9))
        flagged = flagged or s > t
    if not dists:
        return (0, 0.0)
    d = min(dists)
    if d <= near:
        return (0, d)
    return (1 if flagged else 2, d)


__all__ = ["NEAR", "Budget", "BudgetMeter", "uncertainty"]
