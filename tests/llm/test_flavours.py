"""One monitor against servers that behave like vLLM, Ollama, llama.cpp, a hosted API, a bare one.

Each flavour (tests/llm/fakeserver.py) is real HTTP on 127.0.0.1. The monitor
must end with determined verdicts on every one, learn the mode in at most one
refusal per mode, remember it, and fail in one line, fast, where the server
cannot work (no key for a hosted API, a wrong model name, nothing listening).
"""

from __future__ import annotations

import socket

import pytest
from fakeserver import FLAVOURS, FakeLLMServer

from logscan.cache import Cache
from logscan.llm import Monitor, OpenAIBackend
from logscan.records import SceneDescription, SceneObject

BILLBOARD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("stop sign", "on a billboard")), "annotations"
)
ROAD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("tree", "near the road")), "annotations"
)
MANY = [SceneDescription((SceneObject(f"car {i}", "on the road"),), "x") for i in range(10)]

EXPECTED = {  # flavour -> (mode learned, logprobs returned)
    "openai": ("json_schema", True),
    "vllm": ("json_schema", True),
    "ollama": ("json_object_schema", False),  # takes the schema key (and may not enforce it)
    "hosted": ("json_schema", True),
    "llamacpp": ("json_object_schema", True),
    "plain": ("text", False),
}
KEY_ENV = "LOGSCAN_FLAVOUR_KEY"


def monitor(server: FakeLLMServer, cache: Cache | None = None, **kw: object) -> Monitor:
    opts: dict[str, object] = {
        "base_url": server.base_url,
        "model": server.flavour.models[0],
        "api_key_env": KEY_ENV,
        "backoff_s": 0.01,
    }
    opts.update(kw)
    return Monitor(OpenAIBackend(**opts), cache=cache)  # type: ignore[arg-type]


@pytest.fixture(autouse=True)
def key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, FLAVOURS["hosted"].key or "")


@pytest.mark.parametrize("flavour", sorted(EXPECTED))
def test_every_flavour_gives_determined_verdicts_and_remembers_its_mode(flavour, tmp_path) -> None:
    mode, logprobs = EXPECTED[flavour]
    cache = Cache(tmp_path / "c.sqlite")
    with FakeLLMServer(flavour=flavour) as server:
        m = monitor(server, cache)
        bad, ok = m.judge([BILLBOARD, ROAD])
        assert (bad.label, ok.label) == ("anomaly", "normal"), (bad.error, ok.error)
        assert bad.reasons  # per-object reasons in every mode, free text included
        caps = m.capabilities()
        assert (caps["response_format"], caps["logprobs"]) == (mode, logprobs)
        refusals = [r for r in server.chat_requests if r.status != 200]
        assert len(server.answer_requests) == 2 and len(refusals) <= 3  # one per refused feature
        assert m.stats.requests == len(server.chat_requests) and m.stats.undetermined == 0
        # a new scan with the same cache: answers and capabilities come from it
        server.reset()
        again = monitor(server, cache)
        assert [v.label for v in again.judge([BILLBOARD, ROAD])] == ["anomaly", "normal"]
        assert server.chat_requests == [] and again.stats.cache_hits == 2
        # a new description: asked straight in the learned mode, no refusal
        again.judge([SceneDescription((SceneObject("bus"),), "x")])
        assert [r.status for r in server.chat_requests] == [200]
        assert again.capabilities()["learned_from"] == "cache"


def test_learned_capabilities_expire_after_the_ttl(tmp_path) -> None:
    cache = Cache(tmp_path / "c.sqlite")
    with FakeLLMServer(flavour="llamacpp") as server:
        monitor(server, cache).judge([BILLBOARD])
        server.reset()
        stale = Monitor(
            OpenAIBackend(base_url=server.base_url, model="smollm2"),
            cache=cache,
            capabilities_ttl_s=0.0,
        )
        stale.judge([ROAD])
        assert [r.status for r in server.chat_requests] == [500, 200]  # learned again


def test_hosted_api_without_key_stops_after_threshold_requests(monkeypatch) -> None:
    monkeypatch.delenv(KEY_ENV)
    with FakeLLMServer(flavour="hosted") as server:
        m = monitor(server)
        verdicts = m.judge(MANY)
        assert len(server.chat_requests) == 3  # breaker_threshold, then nothing
    assert all(v.label == "undetermined" and v.score is None for v in verdicts)
    assert m.stats.requests == 3 and m.stats.failed == 3 and m.stats.skipped_by_breaker == 7
    skipped = [v for v in verdicts if v.error and v.error.startswith("not asked: ")]
    assert len(skipped) == 7
    assert skipped[0].error == f"not asked: {m.tripped}"
    assert m.tripped is not None and "HTTP 401" in m.tripped and KEY_ENV in m.tripped


def test_wrong_model_name_stops_with_the_name_in_the_cause() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        m = monitor(server, model="qwen2.5-7b")
        verdicts = m.judge(MANY)
        assert len(server.chat_requests) == 3
    assert all(v.label == "undetermined" for v in verdicts)
    assert m.tripped is not None and "model 'qwen2.5-7b' is not served here" in m.tripped


def test_nothing_listening_stops_fast_and_sends_nothing_more() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    m = Monitor(OpenAIBackend(base_url=f"http://127.0.0.1:{port}/v1", model="m", backoff_s=0.01))
    verdicts = m.judge(MANY)
    assert all(v.label == "undetermined" for v in verdicts)
    assert m.stats.requests == 3 and m.stats.skipped_by_breaker == 9
    assert m.tripped is not None and "cannot connect" in m.tripped


def test_forced_mode_is_used_without_learning(tmp_path) -> None:
    with FakeLLMServer(flavour="vllm") as server:
        m = monitor(server, structured="json_object", logprobs=False)
        (v,) = m.judge([BILLBOARD])
        (req,) = server.chat_requests
    assert req.body["response_format"] == {"type": "json_object"} and "logprobs" not in req.body
    assert 'exactly the keys "objects", "overall"' in req.body["messages"][1]["content"]
    assert v.label == "anomaly" and m.capabilities()["learned_from"] == "config"
