"""A circuit breaker per LLM endpoint: stop asking a server that cannot answer.

A scan of thousands of frames against a server with a wrong key, a wrong model
name, a refused format or nothing listening used to send every request (with
retries) and end with every frame undetermined. The breaker counts consecutive
failures of the same kind; after ``threshold`` of them it opens, the backend
sends nothing more, and the monitor marks the remaining frames as not judged.
Deterministic faults (auth, model, URL, format, connection refused) count per
attempt; transient ones (timeouts, 5xx, broken bodies) count once a request has
used up its retries.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Failure kinds that no retry can fix: counted per attempt, not retried.
FATAL_KINDS = frozenset({"auth", "model", "not_found", "format", "bad_request"})


@dataclass
class CircuitBreaker:
    """Consecutive failures of one kind; open after ``threshold`` (see the module docstring)."""

    endpoint: str
    threshold: int = 3
    kind: str = ""
    count: int = 0
    cause: str = ""
    opened: bool = False
    history: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.threshold = max(1, int(self.threshold))

    @property
    def is_open(self) -> bool:
        return self.opened

    def success(self) -> None:
        if not self.opened:
            self.kind, self.count, self.cause = "", 0, ""

    def failure(self, kind: str, cause: str) -> bool:
        """Record one failure; ``True`` when this one opened the breaker."""
        if self.opened:
            return False
        if kind == self.kind:
            self.count += 1
        else:
            self.kind, self.count = kind, 1
        self.cause = cause
        if self.count >= self.threshold:
            self.opened = True
            self.history.append(f"{kind}: {cause}")
            return True
        return False

    def line(self) -> str:
        """The one line a user sees: endpoint and cause."""
        return f"{self.endpoint}: {self.cause}"


__all__ = ["FATAL_KINDS", "CircuitBreaker"]
