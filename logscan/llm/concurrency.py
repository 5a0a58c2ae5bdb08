"""How many requests one LLM endpoint gets at once: learned from the server, else adapted.

A local server (llama.cpp, Ollama, a single-GPU vLLM) works on a fixed number of
requests at once; what it cannot start waits in its queue, and a client that
times out a queued request and sends it again makes the server do the work
twice. :class:`AdaptiveLimit` hands out leases in order (first come, first
served) and keeps at most ``limit`` out:

* where the server says how many requests it serves at once (llama.cpp's
  ``/props`` ``total_slots`` or ``/slots``), the limit is that number
  (``source = "slots"``), capped by ``maximum``;
* otherwise it adapts (AIMD, ``source = "adaptive"``): it starts at 1, grows by
  one after ``limit`` answers in a row that came while the limit was full and
  whose time to first token stayed near the time one request alone takes, and
  steps back when a request's first token came late (the server queued it:
  that level becomes the ceiling), halves on a timeout, a 429 or a 503, and
  caps itself below the level at which the server cut an answer short
  (llama-cpp-python stops a streamed answer when another request arrives). A
  ceiling set by a queue is tried again after ``RECOVER_AFTER`` answers at it (a
  server is busy for a while, or the client's own machine was), one level at a
  time; one set by a cut-short answer stays: that server will not change;
* ``adaptive=False`` keeps ``maximum`` (``source = "config"``).

The limit outlives event loops (the monitor runs one per batch); leases do not.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
from collections import deque

#: A first token this many times later than one request alone, plus ``QUEUED_SHARE`` of one
#: request's whole time alone (at least ``QUEUED_S``), was queued behind another request.
QUEUED_FACTOR = 2.0
QUEUED_SHARE = 0.25
QUEUED_S = 0.05
#: Late first tokens in a row (several in flight) that mean the server queues.
QUEUED_IN_A_ROW = 2
#: Answers at a queue-set ceiling after which one more request at once is tried again.
RECOVER_AFTER = 50
#: Fault kinds that say the server is overloaded (halve the limit).
OVERLOAD_KINDS = frozenset({"timeout", "http_429", "http_503"})


class AdaptiveLimit:
    """Leases of one endpoint's concurrency (see the module docstring)."""

    def __init__(self, maximum: int, *, adaptive: bool = True) -> None:
        self.maximum = max(1, int(maximum))
        self.adaptive = bool(adaptive)
        self.source = "adaptive" if self.adaptive else "config"
        #: The level a fixed limit returns to after a back-off.
        self.target = self.maximum
        self.limit = 1 if self.adaptive else self.maximum
        self.ceiling = self.maximum
        self.slots: int | None = None
        self.in_use = 0
        self.peak = 0
        #: Every change of the limit, with why (run.json and ``logscan llm check`` show them).
        self.changes: list[str] = []
        self._waiters: deque[asyncio.Future[None]] = deque()
        #: requests on the wire now, and those waiting for it (see :meth:`on_wire`)
        self.active = 0
        self._wire: deque[asyncio.Future[None]] = deque()
        self._solo: deque[float] = deque(maxlen=16)
        self._solo_total: deque[float] = deque(maxlen=16)
        self._good = 0
        self._cooldown = 0
        #: Late first tokens in a row with several in flight (one is jitter, two are a queue).
        self._late = 0
        #: Answers since the ceiling was last set; whether a cut-short answer set it.
        self._at_ceiling = 0
        self._hard = False

    # -- leases ---------------------------------------------------------------
    async def acquire(self, front: bool = False) -> int:
        """Wait for a lease (in arrival order; ``front``: before every waiter); the number in
        flight once it is granted."""
        if self.in_use < self.limit and not self._waiters:
            self._grant()
            return self.in_use
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        if front:
            self._waiters.appendleft(fut)
        else:
            self._waiters.append(fut)
        try:
            await fut
        except asyncio.CancelledError:
            if fut.done() and not fut.cancelled():
                self.release()  # granted, then cancelled before it ran
            else:
                self._drop(fut)
            raise
        return self.in_use

    async def on_wire(self, wait: bool = False) -> None:
        """A request goes out; with ``wait`` (its lease is one too many since the limit was
        lowered) only once fewer than ``limit`` are on the wire, so a retry does not crowd
        the server that just pushed back."""
        loop = asyncio.get_running_loop()
        while wait and self.active >= self.limit:
            fut: asyncio.Future[None] = loop.create_future()
            self._wire.append(fut)
            try:
                await fut
            finally:
                with contextlib.suppress(ValueError):
                    self._wire.remove(fut)
        self.active += 1

    def off_wire(self) -> None:
        self.active = max(0, self.active - 1)
        self._wake_wire()

    def _wake_wire(self) -> None:
        while self._wire:
            fut = self._wire.popleft()
            if not fut.done():
                fut.set_result(None)

    def release(self) -> None:
        self.in_use = max(0, self.in_use - 1)
        self._wake()

    def _grant(self) -> None:
        self.in_use += 1
        self.peak = max(self.peak, self.in_use)

    def _drop(self, fut: asyncio.Future[None]) -> None:
        with contextlib.suppress(ValueError):
            self._waiters.remove(fut)

    def _wake(self) -> None:
        while self._waiters and self.in_use < self.limit:
            fut = self._waiters.popleft()
            if fut.done():
                continue
            self._grant()
            fut.set_result(None)

    # -- what the server told us ----------------------------------------------
    def learn_slots(self, slots: int) -> None:
        """The server serves ``slots`` requests at once: use that (at most ``maximum``)."""
        self.slots = max(1, int(slots))
        self.adaptive = False
        self.source = "slots"
        self.target = self.ceiling = min(self.slots, self.maximum)
        self._set(self.target, f"the server has {self.slots} slot(s)")

    def _note(self, change: str) -> None:
        """Keep ``change`` among the last 20 (run.json and ``logscan llm check`` show them)."""
        self.changes = [*self.changes, change][-20:]

    def _set(self, limit: int, why: str) -> None:
        limit = max(1, min(limit, self.ceiling, self.maximum))
        if limit != self.limit:
            self._note(f"{self.limit} -> {limit}: {why}")
            self.limit = limit
            self._good = 0
        self._wake()
        self._wake_wire()

    @property
    def baseline_s(self) -> float | None:
        """The median time to first token of a request alone (``None`` before one)."""
        return statistics.median(self._solo) if self._solo else None

    def success(
        self, latency_s: float | None, in_flight: int, total_s: float | None = None
    ) -> None:
        """An answer came; ``latency_s``: its time to first token (or its whole time),
        ``total_s``: its whole time."""
        slack = (
            max(QUEUED_S, QUEUED_SHARE * statistics.median(self._solo_total))
            if self._solo_total
            else QUEUED_S
        )
        if latency_s is not None and in_flight <= 1:
            self._solo.append(latency_s)
            self._solo_total.append(total_s if total_s is not None else latency_s)
        base = self.baseline_s
        if (
            base is not None
            and latency_s is not None
            and in_flight > 1
            and latency_s > QUEUED_FACTOR * base + slack
        ):
            self._late += 1
            # one late first token can be the client's own machine; two in a row, the server
            if self.adaptive and self._late >= QUEUED_IN_A_ROW:  # queues: fewer at once
                self.ceiling = max(1, min(self.ceiling, in_flight - 1))
                self._at_ceiling = 0
                self._set(
                    min(self.limit, in_flight - 1),
                    f"first token after {latency_s:.2f} s with {in_flight} in flight "
                    f"({base:.2f} s alone): the server queues",
                )
            return
        self._late = 0
        if in_flight >= self.limit:
            self._good += 1
        self._recover()
        if self._cooldown > 0:
            self._cooldown -= 1
            return
        grow_to = self.ceiling if self.adaptive else self.target
        if (
            self._good >= self.limit
            and self.limit < grow_to
            and (base is not None or not self.adaptive)
        ):
            self._set(
                self.limit + 1,
                "answers came as fast as one alone" if self.adaptive else "recovered",
            )

    def _recover(self) -> None:
        """Raise a ceiling a queue set by one, after ``RECOVER_AFTER`` answers at it."""
        if not self.adaptive or self._hard or self.ceiling >= self.maximum:
            return
        if self.limit < self.ceiling:
            return
        self._at_ceiling += 1
        if self._at_ceiling >= RECOVER_AFTER:
            self._at_ceiling = 0
            self.ceiling += 1
            self._note(
                f"ceiling {self.ceiling - 1} -> {self.ceiling}: {RECOVER_AFTER} answers at it, "
                "trying one more at once"
            )

    def overload(self, kind: str) -> None:
        """A timeout, 429 or 503: halve the limit and hold it a while."""
        if kind not in OVERLOAD_KINDS:
            return
        new = max(1, self.limit // 2)
        self._cooldown = 4 * max(1, new)
        self._set(new, f"{kind.replace('_', ' ')}: backing off")

    def interrupted(self, in_flight: int) -> None:
        """The server cut an answer short when another request came: stay below ``in_flight``."""
        self.ceiling = max(1, in_flight - 1)
        self._hard = True
        self.target = min(self.target, self.ceiling)
        self._set(self.ceiling, f"the server cut an answer short with {in_flight} in flight")

    @property
    def hard_ceiling(self) -> int | None:
        """The ceiling a cut-short answer set (the server's own limit), else ``None``."""
        return self.ceiling if self._hard else None

    def remember_ceiling(self, ceiling: int) -> None:
        """Adopt a ceiling an earlier scan learned from a cut-short answer (adaptive only)."""
        if not self.adaptive or ceiling < 1:
            return
        self.ceiling = min(self.ceiling, int(ceiling))
        self._hard = True
        self.target = min(self.target, self.ceiling)
        self._note(
            f"ceiling {self.ceiling}: remembered (the server cut an answer short with "
            f"{self.ceiling + 1} in flight)"
        )
        self._set(min(self.limit, self.ceiling), "remembered ceiling")

    def summary(self) -> dict[str, object]:
        """What run.json and ``logscan llm check`` say about the concurrency used."""
        base = self.baseline_s
        return {
            "concurrency": self.limit,
            "source": self.source,
            "slots": self.slots,
            "maximum": self.maximum,
            "peak_in_flight": self.peak,
            "ttft_alone_s": None if base is None else round(base, 3),
            "changes": list(self.changes),
        }


__all__ = [
    "OVERLOAD_KINDS",
    "QUEUED_FACTOR",
    "QUEUED_S",
    "QUEUED_SHARE",
    "RECOVER_AFTER",
    "AdaptiveLimit",
]
