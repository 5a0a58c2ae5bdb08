"""``llm.budget``: the frames asked are the most uncertain ones, and a rescan asks only the rest.

A real monitor against the loopback server (tests/llm/fakeserver.py); the frames
are ScoredFrames with known scores against one detector's threshold of 1.0.
"""

from __future__ import annotations

from fakeserver import FakeLLMServer

from logscan.cache import Cache
from logscan.llm import Monitor, OpenAIBackend
from logscan.llm.budget import Budget, uncertainty
from logscan.pipeline.llm_plan import LLMPlan
from logscan.pipeline.records import ScoredFrame
from logscan.pipeline.run import NullProgress
from logscan.records import SceneDescription, SceneObject

#: embedding scores against a threshold of 1.0: near it (0.9-1.1), flagged far above, far below
SCORES = [0.2, 1.05, 3.0, 0.95, 0.5, 2.5, 1.2, 0.1, 0.98, 4.0]
THRESHOLDS = {"embedding": 1.0}


class _Ctx:
    """What LLMPlan.ask reads of a ScanContext: the monitor of a profile, and progress."""

    def __init__(self, monitor: Monitor) -> None:
        self._m, self.progress = monitor, NullProgress()

    def monitor(self, profile: str) -> Monitor:
        return self._m


def _rows() -> list[ScoredFrame]:
    return [
        ScoredFrame(
            "/cam", i, f"d{i}", SceneDescription((SceneObject(f"thing {i}", "on the road"),), "t"),
            {"embedding": s},
        )
        for i, s in enumerate(SCORES)
    ]  # fmt: skip


def _ask(server: FakeLLMServer, cache: Cache, budget: str) -> tuple[LLMPlan, Monitor]:
    backend = OpenAIBackend(base_url=server.base_url, model="fake", logprobs=False)
    m = Monitor(backend, cache=cache)
    plan = LLMPlan(Budget.parse(budget))  # type: ignore[arg-type]
    rows = _rows()
    plan.collect("driving", rows, range(len(rows)), THRESHOLDS)
    plan.ask(_Ctx(m))  # type: ignore[arg-type]
    return plan, m


def test_budget_asks_the_most_uncertain_frames_and_a_rescan_asks_only_the_rest(tmp_path) -> None:
    ranked = sorted(
        range(len(SCORES)), key=lambda i: uncertainty({"embedding": SCORES[i]}, THRESHOLDS)
    )
    # nearest the threshold first (tier 0), then flagged, then the rest
    assert ranked[:4] == [8, 1, 3, 6] and SCORES[ranked[4]] > 1.0
    cache = Cache(tmp_path / "c.sqlite")
    with FakeLLMServer(slots=1, latency_s=0.05) as server:
        plan, _ = _ask(server, cache, "3")
        rows = _rows()
        got, counts = plan.verdicts_for("log", "driving", rows, list(range(len(rows))))
        asked = {i for i, v in enumerate(got) if v is not None}
        assert asked == set(ranked[:3]) and len(server.chat_requests) == 3
        assert counts["llm_not_asked_budget"] == 7 and counts["llm_requests"] == 3
        s = plan.summary()
        assert s["requests_spent"] == 3 and s["frames_asked"] == 3 and s["frames_not_asked"] == 7
        assert {d["t_ns"] for d in s["not_asked"]} == set(ranked[3:])
        # a larger budget: the three answered come from the cache, three more are asked
        server.reset()
        again, m2 = _ask(server, cache, "3")
        got2, _ = again.verdicts_for("log", "driving", rows, list(range(len(rows))))
        assert {i for i, v in enumerate(got2) if v is not None} == set(ranked[:6])
        assert len(server.chat_requests) == 3 and m2.stats.cache_hits == 3
        sent = [r.body["messages"][-1]["content"] for r in server.chat_requests]
        assert all(any(f"thing {i}" in c for c in sent) for i in ranked[3:6])


def test_budget_parsing() -> None:
    import pytest

    from logscan.errors import ConfigError

    assert Budget.parse("200") == Budget(requests=200) and Budget.parse(50) == Budget(requests=50)
    assert Budget.parse("20m") == Budget(seconds=1200.0)
    assert Budget.parse("1h30m").seconds == 5400.0 and Budget.parse("90s").seconds == 90.0
    assert Budget.parse("") is None and Budget.parse(None) is None
    assert str(Budget.parse("20m")) == "20 min" and str(Budget.parse("7")) == "7 requests"
    with pytest.raises(ConfigError, match="'20 minutes'"):
        Budget.parse("20 minutes")


def test_a_time_budget_stops_new_descriptions_once_spent(tmp_path) -> None:
    with FakeLLMServer(slots=1, latency_s=0.4, ttft_s=0.05) as server:
        plan, m = _ask(server, Cache(tmp_path / "c.sqlite"), "1s")
        sent = len(server.chat_requests)
        abandoned = [r for r in server.chat_requests if r.abandoned]
    s = plan.summary()
    assert 1 <= sent <= 4 and s["descriptions_asked"] == sent
    assert s["descriptions_not_asked"] == 10 - sent and s["seconds_spent"] < 1.0 + 0.4 * 4
    assert not abandoned and m.stats.failed == 0  # what was in flight at the end was waited for
