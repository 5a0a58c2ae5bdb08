"""The monitor end to end over the loopback server: faults, caching, dedup, ensembles, secrets."""

from __future__ import annotations

import asyncio
import logging
import pickle
import re
from pathlib import Path

import pytest
from fakeserver import Behaviour, FakeLLMServer

from logscan.cache import Cache
from logscan.errors import ConfigError
from logscan.llm import Monitor, make_backend
from logscan.records import SceneDescription, SceneObject

BILLBOARD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("stop sign", "on a billboard")), "annotations"
)
ROAD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("tree", "near the road")), "annotations"
)
EMPTY = SceneDescription((), "annotations")


def monitor(server: FakeLLMServer, cache: Cache | None = None, **kw: object) -> Monitor:
    opts = {
        k: kw.pop(k)
        for k in list(kw)
        if k in ("max_retries", "timeout_s", "logprobs", "structured", "api_key_env", "model")
    }
    opts.setdefault("model", "fake")
    backend = make_backend("openai", base_url=server.base_url, backoff_s=0.01, **opts)
    return Monitor(backend, cache=cache, **kw)  # type: ignore[arg-type]


def test_judge_gives_verdicts_in_order_with_reasons(llm_server) -> None:
    m = monitor(llm_server)
    v_bad, v_ok, v_empty = m.judge([BILLBOARD, ROAD, EMPTY])
    assert (v_bad.label, v_bad.score) == ("anomaly", pytest.approx(0.9))  # the label logprob
    assert v_bad.reasons == ("stop sign on a billboard: could confuse the robot",)
    assert (v_ok.label, v_ok.score) == ("normal", pytest.approx(0.2))
    assert v_bad.backend == "openai" and v_bad.model == "fake"
    # an empty description is judged normal without asking the LLM
    assert (v_empty.label, v_empty.score) == ("normal", 0.0) and "not asked" in v_empty.raw
    assert len(llm_server.chat_requests) == 2 and m.stats.empty == 1
    assert llm_server.chat_requests[0].body["response_format"]["type"] == "json_schema"


def test_free_text_mode_parses_the_paper_format(llm_server) -> None:
    m = monitor(llm_server, structured=False)
    (v,) = m.judge([BILLBOARD])
    assert "response_format" not in llm_server.chat_requests[0].body
    assert v.label == "anomaly" and [o.anomaly for o in v.objects] == [False, True]


@pytest.mark.parametrize("fault", ["429", "500", "malformed", "truncated", "hang"])
def test_every_fault_ends_as_verdict_or_undetermined(llm_server, fault: str) -> None:
    llm_server.hang_s = 3.0  # past the timeout, which a good answer on a busy box is not
    llm_server.script(Behaviour(fault, retry_after="0"), Behaviour(fault, retry_after="0"))
    strict = monitor(llm_server, max_retries=0, timeout_s=1.0)
    (v,) = strict.judge([BILLBOARD])
    assert v.label == "undetermined" and v.score is None and v.error
    assert strict.stats.undetermined == 1 and strict.stats.errors == 1
    patient = monitor(llm_server, max_retries=3, timeout_s=1.0)
    (v2,) = patient.judge([BILLBOARD])
    assert v2.label == "anomaly" and v2.error is None


def test_unparseable_answer_is_undetermined_kept_raw_and_not_cached(llm_server, tmp_path) -> None:
    cache = Cache(tmp_path / "c.sqlite")
    llm_server.script(Behaviour("text", content="I cannot decide."))
    m = monitor(llm_server, cache)
    (v,) = m.judge([BILLBOARD])
    assert v.label == "undetermined" and v.raw == "I cannot decide." and v.score is None
    assert [st.namespace for st in cache.stats()] == ["llm_caps"]  # no answer stored
    # this server continues no prefill: the label-scoring probe (one chat request) says so
    assert m.capabilities()["label_scoring"] == "none" and m.stats.probe_requests >= 1
    (v2,) = monitor(llm_server, cache).judge([BILLBOARD])
    assert v2.label == "anomaly" and len(llm_server.chat_requests) == 3


def test_second_run_makes_zero_requests(llm_server, tmp_path) -> None:
    path = tmp_path / "cache.sqlite"
    first = monitor(llm_server, Cache(path)).judge([BILLBOARD, ROAD])
    n = len(llm_server.chat_requests)
    again = monitor(llm_server, Cache(path))
    second = again.judge([BILLBOARD, ROAD])
    assert len(llm_server.chat_requests) == n == 2
    assert again.stats.requests == 0 and again.stats.cache_hits == 2
    assert [v.label for v in second] == [v.label for v in first] and all(v.cached for v in second)


def test_cache_key_changes_with_template_model_and_sampling(llm_server, tmp_path) -> None:
    cache = Cache(tmp_path / "c.sqlite")
    monitor(llm_server, cache).judge([BILLBOARD])
    monitor(llm_server, cache, max_tokens=99).judge([BILLBOARD])
    from logscan.llm import load_templates

    tpl = load_templates("driving", overrides={"system": "Another system context."})
    monitor(llm_server, cache, templates=tpl).judge([BILLBOARD])
    assert len(llm_server.chat_requests) == 3


def test_identical_descriptions_are_asked_once(llm_server) -> None:
    llm_server.latency_s = 0.05
    same = [SceneDescription(BILLBOARD.objects, "annotations", t_ns=i) for i in range(10)]
    m = monitor(llm_server)
    verdicts = m.judge([*same, ROAD, ROAD])
    assert len(llm_server.chat_requests) == 2
    assert m.stats.requests == 2 and m.stats.dedup_hits == 10
    assert [v.label for v in verdicts] == ["anomaly"] * 10 + ["normal"] * 2


def test_ensemble_shuffles_order_and_scores_the_vote_fraction(llm_server) -> None:
    # an order-sensitive judge: anomaly iff the billboard is listed first
    def first_is_billboard(body: dict) -> str:
        scene = body["messages"][1]["content"].split("<scene>\n")[-1]
        bad = scene.startswith("- stop sign on a billboard")
        return '{"objects": [], "overall": "%s"}' % ("anomaly" if bad else "normal")

    llm_server.responder = first_is_billboard
    objs = (
        SceneObject("car"),
        SceneObject("tree"),
        SceneObject("stop sign", "on a billboard"),
        SceneObject("bus"),
    )
    m = monitor(llm_server, ensemble=8, logprobs=False)  # the score is the vote fraction
    desc = SceneDescription(objs, "annotations")
    (v,) = m.judge([desc])
    members = m.variants(desc)
    assert len(members) == 8 and members[0][0] == [0, 1, 2, 3]  # member 0 keeps the logged order
    orders = {
        re.findall(r"<scene>\n(.*?)\n</scene>", r.body["messages"][1]["content"], re.S)[-1]
        for r in llm_server.chat_requests
    }
    distinct = {tuple(order) for order, _ in members}
    assert len(orders) == len(distinct) == m.stats.requests  # repeated orders are asked once
    expected = sum(order[0] == 2 for order, _ in members) / 8
    assert v.score == pytest.approx(expected)
    assert 0.0 < v.score < 1.0 and "ensemble" in v.raw


def test_temperature_samples_are_cached_per_index(llm_server, tmp_path) -> None:
    path = tmp_path / "c.sqlite"
    one = SceneDescription((SceneObject("stop sign", "on a billboard"),), "annotations")
    m = monitor(llm_server, Cache(path), ensemble=3, temperature=0.7, logprobs=False)
    (v,) = m.judge([one])
    # one object: every order is the same prompt; the first request teaches the mode, then
    # the two other samples come in one request with n = 2 (the fake server honours n)
    assert m.stats.requests == 2 and m.stats.n_requests == 1 and v.score == 1.0
    assert [r.body.get("n") for r in llm_server.chat_requests] == [None, 2]
    again = monitor(llm_server, Cache(path), ensemble=3, temperature=0.7, logprobs=False)
    again.judge([one])
    assert again.stats.requests == 0 and again.stats.cache_hits == 3


@pytest.mark.parametrize("flavour", ["llamacpp", "plain", "refuses_n"])
def test_samples_fall_back_to_separate_requests_where_n_is_not_honoured(flavour, tmp_path) -> None:
    from fakeserver import FLAVOURS

    fl = FLAVOURS[flavour] if flavour in FLAVOURS else FLAVOURS["openai"]
    if flavour == "refuses_n":  # a server that answers n > 1 with a 400 naming it
        from dataclasses import replace as dc_replace

        fl = dc_replace(fl, n=False, n_refusal=(400, '{"error": {"message": "n must be 1"}}'))
    one = SceneDescription((SceneObject("stop sign", "on a billboard"),), "annotations")
    with FakeLLMServer(flavour=fl) as server:
        m = monitor(server, ensemble=4, temperature=0.7, model=fl.models[0])
        (v,) = m.judge([one])
        assert v.label == "anomaly" and m.stats.undetermined == 0
        assert m.capabilities()["n"] is False
        assert len(server.answer_requests) == 4  # every sample answered by a choice of its own
        assert len([r for r in server.chat_requests if r.body.get("n")]) == 1  # n asked once only


def test_label_scores_without_logprobs(llm_server) -> None:
    m = monitor(llm_server, logprobs=False)
    bad, ok = m.judge([BILLBOARD, ROAD])
    assert (bad.score, ok.score) == (1.0, 0.0)
    assert not any(r.body.get("logprobs") for r in llm_server.chat_requests)


def test_logprob_score_is_used_when_the_backend_gives_it(llm_server) -> None:
    m = monitor(llm_server, logprobs=True)
    bad, ok = m.judge([BILLBOARD, ROAD])
    assert bad.score == pytest.approx(0.9) and ok.score == pytest.approx(0.2)
    assert (bad.label, ok.label) == ("anomaly", "normal")


def test_manipulation_profile(llm_server) -> None:
    d = SceneDescription(
        (
            SceneObject("purple block"),
            SceneObject("green bowl"),
            SceneObject("spatula with purple head"),
        ),
        "annotations",
        {
            "task": "put the purple blocks in a green bowl",
            "block_color": "purple",
            "bowl_color": "green",
        },
    )
    plain = SceneDescription(
        (*d.objects[:2], SceneObject("black sandal")), "annotations", d.context
    )
    bad, ok = monitor(llm_server, profile="manipulation", structured=False).judge([d, plain])
    assert bad.label == "anomaly" and [o.anomaly for o in bad.objects] == [False, False, True]
    assert ok.label == "normal"


def test_api_key_appears_in_no_file_written(llm_server, tmp_path, monkeypatch) -> None:
    secret = "sk-logscan-test-0123456789abcdef"
    monkeypatch.setenv("LOGSCAN_SECRET_KEY", secret)
    log_file = tmp_path / "run.log"
    handler = logging.FileHandler(log_file)
    root = logging.getLogger()
    root.addHandler(handler)
    old_level = root.level
    root.setLevel(logging.DEBUG)
    try:
        cache = Cache(tmp_path / "cache.sqlite")
        m = monitor(llm_server, cache, api_key_env="LOGSCAN_SECRET_KEY")
        verdicts = m.judge([BILLBOARD, ROAD])
        llm_server.script("500")
        m.judge([SceneDescription((SceneObject("bus"),), "x")])
        logging.getLogger("logscan").info("verdicts: %r monitor: %r", verdicts, vars(m))
        (tmp_path / "backend.pkl").write_bytes(pickle.dumps(m.backend))
        cache.close()
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        handler.close()
    assert llm_server.chat_requests[0].headers["authorization"] == f"Bearer {secret}"
    files = [p for p in Path(tmp_path).rglob("*") if p.is_file()]
    assert any(p.name.startswith("cache.sqlite") for p in files) and log_file.stat().st_size > 0
    for p in files:
        assert secret.encode() not in p.read_bytes(), p


def test_judge_works_inside_a_running_event_loop(llm_server) -> None:
    async def inside() -> str:
        return monitor(llm_server).judge([BILLBOARD])[0].label

    assert asyncio.run(inside()) == "anomaly"


def test_monitor_config_errors(llm_server) -> None:
    with pytest.raises(ConfigError, match="unknown monitor profile"):
        monitor(llm_server, profile="flying")
    with pytest.raises(ConfigError, match="ensemble"):
        monitor(llm_server, ensemble=-1)
    with pytest.raises(ConfigError, match="unknown LLM backend"):
        make_backend("gpt")


def test_each_verdict_is_reported_as_it_is_ready_not_per_batch() -> None:
    import time

    from logscan.llm import OpenAIBackend

    scenes = [SceneDescription((SceneObject(f"sign {i}", "on a pole"),), "t") for i in range(3)]
    empty = SceneDescription((), "t", state="empty")  # answered without a request, reported too
    with FakeLLMServer(slots=1, latency_s=0.3) as server:
        m = Monitor(OpenAIBackend(base_url=server.base_url, model="fake", logprobs=False))
        seen: list[float] = []
        m.on_verdict = lambda: seen.append(time.perf_counter())
        t0 = time.perf_counter()
        m.judge([*scenes, empty])
        end = time.perf_counter()
    assert len(seen) == 4
    # one slot, 0.3 s each: the first verdict came well before the batch ended
    assert seen[1] - t0 < end - t0 - 0.25
