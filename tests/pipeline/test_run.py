"""What a monitor did over a stretch of a scan (``pipeline.run.monitor_work``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from logscan.pipeline.run import monitor_work


@dataclass
class Stats:
    requests: int = 0
    cache_hits: int = 0


@dataclass
class FakeMonitor:
    stats: Stats = field(default_factory=Stats)
    sent: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def records(self) -> list[str]:
        return list(self.sent)


def test_monitor_work_counts_what_the_block_did_and_nothing_before() -> None:
    m = FakeMonitor(Stats(requests=5), ["old"], ["old warning"])
    with monitor_work(m, ("requests", "cache_hits")) as work:
        m.stats.requests += 2
        m.stats.cache_hits += 1
        m.sent.append("new")
        m.warnings.append("new warning")
    assert work.counters == {"llm_requests": 2, "llm_cache_hits": 1}
    assert work.records == ["new"] and work.warnings == ["new warning"]


def test_monitor_work_is_filled_in_when_the_block_raises() -> None:
    m = FakeMonitor()
    with pytest.raises(RuntimeError), monitor_work(m, ("requests",)) as work:
        m.stats.requests += 1
        raise RuntimeError("breaker")
    assert work.counters == {"llm_requests": 1}
