"""``ahead``: work on a helper thread, one step ahead of the caller, in order."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest

from logscan._threads import DEPTH, ahead


def test_results_come_in_order_and_fn_runs_on_one_helper_thread() -> None:
    threads: set[str] = set()

    def square(x: int) -> int:
        threads.add(threading.current_thread().name)
        return x * x

    assert list(ahead(range(50), square)) == [x * x for x in range(50)]
    assert len(threads) == 1 and next(iter(threads)).startswith("logscan-ahead")
    assert list(ahead([], square)) == []


def test_the_caller_takes_the_next_item_while_fn_works_on_this_one() -> None:
    """fn(0) waits until the items iterator has produced item 1: only possible when the
    two run at the same time (a serial map would wait out the timeout and fail)."""
    second_taken = threading.Event()

    def items() -> Iterator[int]:
        yield 0
        second_taken.set()
        yield 1

    def fn(x: int) -> bool:
        return second_taken.wait(timeout=10) if x == 0 else True

    assert list(ahead(items(), fn)) == [True, True]


def test_an_error_from_fn_is_raised_at_its_item_and_one_from_items_at_once() -> None:
    def fn(x: int) -> int:
        if x == 3:
            raise ValueError("bad item 3")
        return x

    got: list[int] = []
    with pytest.raises(ValueError, match="bad item 3"):
        for y in ahead(range(10), fn):
            got.append(y)
    assert got == [0, 1, 2]

    def items() -> Iterator[int]:
        yield 0
        raise OSError("the log ended in a damaged chunk")

    with pytest.raises(OSError, match="damaged chunk"):
        list(ahead(items(), lambda x: x))


def test_closing_early_drops_the_waiting_work_and_stops_the_thread() -> None:
    done: list[int] = []
    gate = threading.Event()

    def fn(x: int) -> int:
        if x > 0:
            gate.wait(timeout=10)
        done.append(x)
        return x

    before = threading.active_count()
    it = ahead(range(1000), fn)
    assert next(it) == 0
    gate.set()
    it.close()  # returns once the running item has finished; the rest never start
    assert len(done) <= DEPTH + 2
    assert threading.active_count() == before
