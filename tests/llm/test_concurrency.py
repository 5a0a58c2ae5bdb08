"""Concurrency that fits the server: slots learned, AIMD otherwise, back-off, no abandoned requests.

The loopback server (tests/llm/fakeserver.py) works on one request at a time
(``slots=1``) and takes 3 s per answer, streamed; what it cannot start waits in
its queue with nothing sent. logscan's timeout (2 s) is shorter than that queue
wait, and still no request times out, none is sent twice, none is abandoned.
"""

from __future__ import annotations

import asyncio
from collections import Counter

import pytest
from fakeserver import Behaviour, FakeLLMServer

from logscan.llm import Monitor, OpenAIBackend
from logscan.llm.concurrency import AdaptiveLimit
from logscan.records import SceneDescription, SceneObject

SCENES = [
    SceneDescription(
        (SceneObject("car", "on the road"), SceneObject(f"sign {i}", "on a pole")), "t"
    )
    for i in range(4)
]


def _monitor(server: FakeLLMServer, **kw: object) -> Monitor:
    opts: dict[str, object] = {"timeout_s": 2.0, "backoff_s": 0.05, "logprobs": False}
    opts.update(kw)
    backend = OpenAIBackend(base_url=server.base_url, model="fake", **opts)  # type: ignore[arg-type]
    return Monitor(backend, concurrency=8)


def _prompts(server: FakeLLMServer) -> Counter[str]:
    return Counter(str(r.body["messages"]) for r in server.chat_requests)


@pytest.mark.parametrize("props", [True, False], ids=["slots-from-props", "adaptive"])
def test_one_slot_3s_server_no_undetermined_no_duplicates_at_a_timeout_below_the_queue_wait(
    props: bool,
) -> None:
    with FakeLLMServer(slots=1, latency_s=3.0, ttft_s=0.2, props=props) as server:
        m = _monitor(server)
        verdicts = m.judge(SCENES)
        prompts = _prompts(server)
        abandoned = [r for r in server.chat_requests if r.abandoned]
    assert [v.label for v in verdicts] == ["normal"] * 4, [v.error for v in verdicts]
    assert m.stats.undetermined == 0 and m.stats.retried == 0
    assert len(prompts) == 4 and set(prompts.values()) == {1}  # each asked once
    assert not abandoned and not any(r.abandoned for r in m.records())
    conc = m.capabilities()["concurrency"]
    if props:  # llama.cpp says it has one slot: nothing ever waits at the server
        assert conc["source"] == "slots" and conc["slots"] == 1 and server.max_open == 1
    else:  # probed 2 once, saw the first token come late, went back to 1 and stays there
        assert conc["source"] == "adaptive" and conc["concurrency"] == 1
        assert server.max_open <= 2 and any("the server queues" in c for c in conc["changes"])
    # every answer was streamed: its first token apart from its whole time
    ok = [r for r in m.records() if r.outcome == "ok"]
    assert len(ok) == 4 and all(r.streamed and r.ttft_s is not None for r in ok)
    assert all(r.ttft_s < r.total_s and r.completion_tokens for r in ok)


def test_adaptive_limit_grows_on_a_server_that_keeps_up() -> None:
    # first tokens well above a busy test machine's scheduling jitter (a late first token
    # with several in flight reads as queueing, and caps the limit below it)
    with FakeLLMServer(latency_s=1.6, ttft_s=1.0) as server:
        many = [SceneDescription((SceneObject(f"car {i}", "on the road"),), "t") for i in range(24)]
        m = _monitor(server, concurrency=4)
        m.judge(many)
    conc = m.capabilities()["concurrency"]
    assert conc["concurrency"] == 4 and server.max_inflight == 4
    assert conc["changes"][0].startswith("1 -> 2")


@pytest.mark.parametrize("status", ["429", "503"])
def test_429_and_503_halve_the_limit_and_every_frame_is_still_judged(status: str) -> None:
    with FakeLLMServer(latency_s=0.05) as server:
        fault = (
            Behaviour("429", retry_after="0")
            if status == "429"
            else Behaviour("status", status=503)
        )
        server.script(fault, fault)
        m = _monitor(server, adaptive=False, concurrency=4)
        verdicts = m.judge(SCENES)
    conc = m.capabilities()["concurrency"]
    assert all(v.label == "normal" for v in verdicts) and m.stats.retried == 2
    assert any(f"http {status}: backing off" in c for c in conc["changes"])
    assert conc["changes"][0] == f"4 -> 2: http {status}: backing off"


def test_limit_unit_rules() -> None:
    lim = AdaptiveLimit(8)
    assert lim.limit == 1 and lim.source == "adaptive"
    lim.success(0.1, 1, 1.0)  # alone, full: grow
    assert lim.limit == 2
    lim.success(0.1, 2, 1.0)
    lim.success(0.1, 2, 1.0)
    assert lim.limit == 3
    lim.success(1.5, 3, 2.0)  # one late first token with 3 in flight: jitter, no change
    assert lim.limit == 3
    lim.success(1.5, 3, 2.0)  # a second in a row: the server queues -> 2, and the ceiling
    assert lim.limit == 2 and lim.ceiling == 2
    for _ in range(10):
        lim.success(0.1, 2, 1.0)
    assert lim.limit == 2  # never past the ceiling
    lim.overload("timeout")
    assert lim.limit == 1
    lim.overload("http_400")  # not an overload
    assert lim.limit == 1
    lim.interrupted(2)
    assert lim.ceiling == 1
    fixed = AdaptiveLimit(8)
    fixed.learn_slots(4)
    assert (fixed.limit, fixed.source, fixed.slots) == (4, "slots", 4)


def test_a_ceiling_a_queue_set_is_tried_again_one_set_by_a_cut_answer_is_not() -> None:
    from logscan.llm.concurrency import RECOVER_AFTER

    lim = AdaptiveLimit(8)
    lim.success(0.1, 1, 1.0)  # 1 -> 2
    lim.success(1.5, 2, 2.0)
    lim.success(1.5, 2, 2.0)  # the server queued two in a row: ceiling 1
    assert (lim.limit, lim.ceiling) == (1, 1)
    for _ in range(RECOVER_AFTER - 1):
        lim.success(0.1, 1, 1.0)
    assert lim.ceiling == 1  # not yet
    lim.success(0.1, 1, 1.0)  # the RECOVER_AFTER-th answer at the ceiling: try one more
    assert lim.ceiling == 2 and "trying one more at once" in lim.changes[-2]
    assert lim.limit == 2  # and grown to it at once
    lim.success(1.5, 2, 2.0)
    lim.success(1.5, 2, 2.0)  # still queues: back to 1, and the count starts again
    assert (lim.limit, lim.ceiling) == (1, 1)
    # a server that cuts an answer short with two in flight will not change
    cut = AdaptiveLimit(8)
    cut.success(0.1, 1, 1.0)
    cut.interrupted(2)
    for _ in range(3 * RECOVER_AFTER):
        cut.success(0.1, 1, 1.0)
    assert (cut.limit, cut.ceiling) == (1, 1)


def test_leases_are_granted_in_order() -> None:
    lim = AdaptiveLimit(1, adaptive=False)
    order: list[int] = []

    async def one(i: int) -> None:
        await lim.acquire()
        order.append(i)
        await asyncio.sleep(0.01)
        lim.release()

    async def main() -> None:
        await asyncio.gather(*(one(i) for i in range(6)))

    asyncio.run(main())
    assert order == list(range(6)) and lim.in_use == 0 and lim.peak == 1


def test_interrupting_server_caps_the_limit_and_the_cut_answer_is_asked_again() -> None:
    # llama-cpp-python ends a streamed answer when another request arrives
    with FakeLLMServer(slots=1, latency_s=0.6, ttft_s=0.05, interrupt=True) as server:
        m = _monitor(server)
        verdicts = m.judge(SCENES)
    conc = m.capabilities()["concurrency"]
    assert all(v.label == "normal" for v in verdicts), [v.error for v in verdicts]
    assert conc["concurrency"] == 1 and conc["changes"]
    assert sum(r.outcome == "interrupted" for r in m.records()) <= 1


def test_the_ceiling_a_cut_answer_taught_is_remembered_by_the_next_scan(tmp_path) -> None:
    from logscan.cache import Cache

    cache = Cache(tmp_path / "c.sqlite")
    with FakeLLMServer(slots=1, latency_s=0.3, ttft_s=0.05, interrupt=True) as server:
        first = _monitor(server)
        first.cache = cache
        first.judge(SCENES)
        assert sum(r.outcome == "interrupted" for r in first.records()) == 1
        assert first.capabilities()["concurrency_ceiling"] == 1
        # a later scan of other scenes, against the same endpoint: it does not try two again
        again = _monitor(server)
        again.cache = cache
        others = [
            SceneDescription((SceneObject("bus", "on the road"), SceneObject(f"tree {i}")), "t")
            for i in range(4)
        ]
        verdicts = again.judge(others)
    assert all(v.label == "normal" for v in verdicts), [v.error for v in verdicts]
    assert not any(r.outcome == "interrupted" for r in again.records())
    conc = again.capabilities()["concurrency"]
    assert conc["peak_in_flight"] == 1 and "remembered" in conc["changes"][0]
