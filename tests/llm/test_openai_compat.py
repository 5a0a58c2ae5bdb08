"""The openai backend against a real HTTP server on 127.0.0.1: concurrency, retries, faults."""

from __future__ import annotations

import asyncio
import pickle
import time

import pytest
from fakeserver import Behaviour, FakeLLMServer

from logscan.errors import ConfigError, LLMError
from logscan.llm import LLMRequest, OpenAIBackend, make_backend
from logscan.llm.openai_compat import retry_after_s

SCENE = "Now judge:\n<scene>\n- stop sign on a billboard\n</scene>\n"
REQ = LLMRequest(messages=[{"role": "user", "content": SCENE}], max_tokens=64)


def backend(server: FakeLLMServer, **kw: object) -> OpenAIBackend:
    opts: dict[str, object] = {"base_url": server.base_url, "model": "fake", "backoff_s": 0.01}
    opts.update(kw)
    return make_backend("openai", **opts)  # type: ignore[return-value]


async def _many(b: OpenAIBackend, n: int) -> list[str]:
    try:
        return [r.text for r in await asyncio.gather(*(b.complete(REQ) for _ in range(n)))]
    finally:
        await b.aclose()


def test_concurrency_bounds_wall_time_to_latency_times_n_over_c(llm_server) -> None:
    llm_server.latency_s = 0.2
    b = backend(llm_server, concurrency=4)
    t0 = time.perf_counter()
    texts = asyncio.run(_many(b, 16))
    wall = time.perf_counter() - t0
    assert len(texts) == 16 and all("Overall Scenario Classification: Anomaly." in t for t in texts)
    assert 0.78 <= wall < 2.0  # L*N/C = 0.8 s; sequential would be 3.2 s (slack for a busy CI box)
    assert llm_server.max_inflight == 4


def test_429_honours_retry_after(llm_server) -> None:
    llm_server.script(Behaviour("429", retry_after="0.4"))
    b = backend(llm_server)
    t0 = time.perf_counter()
    (text,) = asyncio.run(_many(b, 1))
    assert time.perf_counter() - t0 >= 0.4
    assert "Anomaly" in text and b.stats.attempts == 2 and b.stats.retries == 1


@pytest.mark.parametrize(
    "fault", ["500", "malformed", "truncated", "hang", Behaviour("status", status=503)]
)
def test_transient_faults_are_retried(llm_server, fault: object) -> None:
    llm_server.hang_s = 2.0
    llm_server.script(fault, fault)  # type: ignore[arg-type]
    b = backend(llm_server, timeout_s=0.3)
    (text,) = asyncio.run(_many(b, 1))
    assert "Overall Scenario Classification" in text
    assert b.stats.attempts == 3 and b.stats.retries == 2 and len(llm_server.chat_requests) == 3


def test_retries_exhausted_raise_llm_error_with_url(llm_server) -> None:
    llm_server.script(*["500"] * 3)
    b = backend(llm_server, max_retries=2)
    with pytest.raises(LLMError, match=r"chat/completions': HTTP 500 \(after 3 attempts\)"):
        asyncio.run(_many(b, 1))
    assert b.stats.failures == 1


def test_client_errors_are_not_retried(llm_server) -> None:
    llm_server.script(Behaviour("status", status=404))
    b = backend(llm_server)
    with pytest.raises(LLMError, match="HTTP 404"):
        asyncio.run(_many(b, 1))
    assert b.stats.attempts == 1


def test_schema_refused_falls_back_to_free_text(llm_server) -> None:
    llm_server.script(Behaviour("status", status=400))
    b = backend(llm_server)
    req = LLMRequest(messages=REQ.messages, json_schema={"type": "object"})
    resp = asyncio.run(b.complete(req))
    first, second = llm_server.chat_requests
    assert "response_format" in first.body and "response_format" not in second.body
    assert resp.structured is False and "Overall Scenario Classification" in resp.text


def test_api_key_read_from_env_at_request_time_and_never_kept(llm_server, monkeypatch) -> None:
    monkeypatch.setenv("LOGSCAN_TEST_KEY", "sk-first")
    b = backend(llm_server, api_key_env="LOGSCAN_TEST_KEY")
    asyncio.run(_many(b, 1))
    monkeypatch.setenv("LOGSCAN_TEST_KEY", "sk-second")
    asyncio.run(_many(b, 1))
    assert [r.headers["authorization"] for r in llm_server.chat_requests] == [
        "Bearer sk-first",
        "Bearer sk-second",
    ]
    assert b"sk-second" not in pickle.dumps(b) and "sk-second" not in repr(b)
    monkeypatch.delenv("LOGSCAN_TEST_KEY")
    with pytest.raises(LLMError, match=r"'LOGSCAN_TEST_KEY'.*not set"):
        asyncio.run(_many(b, 1))


def test_logprobs_give_the_anomaly_probability(llm_server) -> None:
    b = backend(llm_server, logprobs=True)
    resp = asyncio.run(b.complete(REQ))
    assert llm_server.chat_requests[0].body["logprobs"] is True
    assert resp.p_anomaly == pytest.approx(0.9)


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match="option 'model'"):
        OpenAIBackend(base_url="http://x/v1")
    with pytest.raises(ConfigError, match="not an http"):
        OpenAIBackend(base_url="ftp://x", model="m")
    with pytest.raises(ConfigError, match="variable NAME"):
        OpenAIBackend(model="m", api_key_env="sk-abc def")


def test_retry_after_parsing() -> None:
    assert retry_after_s("2.5") == 2.5
    assert retry_after_s(None) is None and retry_after_s("soon") is None
    assert retry_after_s("Wed, 21 Oct 2015 07:28:00 GMT") == 0.0


def test_models_endpoint_is_served(llm_server) -> None:
    import httpx

    data = httpx.get(f"{llm_server.base_url}/models").json()
    assert data["data"][0]["id"] == "fake-llm"
