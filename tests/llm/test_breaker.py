"""The circuit breaker: consecutive failures of one kind open it; anything else resets."""

from __future__ import annotations

from logscan.llm.breaker import CircuitBreaker


def test_opens_after_threshold_consecutive_failures_of_one_kind() -> None:
    b = CircuitBreaker("http://h/v1", threshold=3)
    assert not b.failure("auth", "HTTP 401") and not b.failure("auth", "HTTP 401")
    assert b.failure("auth", "HTTP 401: no key") and b.is_open
    assert b.line() == "http://h/v1: HTTP 401: no key"
    assert not b.failure("auth", "again")  # opens once
    b.success()
    assert b.is_open  # an open breaker stays open for the scan


def test_a_success_or_another_kind_resets_the_count() -> None:
    b = CircuitBreaker("e", threshold=2)
    b.failure("timeout", "t")
    b.success()
    b.failure("timeout", "t")
    assert not b.is_open
    b.failure("connect", "c")
    assert not b.is_open and b.count == 1
    b.failure("connect", "c")
    assert b.is_open and b.kind == "connect"
