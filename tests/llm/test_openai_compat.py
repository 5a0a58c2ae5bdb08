"""The openai backend against a real HTTP server on 127.0.0.1: concurrency, retries, faults."""

from __future__ import annotations

import asyncio
import pickle
import time

import pytest
from fakeserver import Behaviour, FakeLLMServer

from logscan.errors import ConfigError, LLMError
from logscan.llm import LLMRequest, OpenAIBackend, make_backend
from logscan.llm.base import BreakerOpen, FormatRefused, RequestFailed
from logscan.llm.openai_compat import is_local_url, retry_after_s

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
    b = backend(llm_server, concurrency=4, logprobs=False, adaptive=False)  # fixed: always 4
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
    # the timeout must cut the hang but not the good third answer on a busy CI box (0.3 s
    # once timed out a good answer there: 4 attempts)
    llm_server.hang_s = 4.0
    llm_server.script(fault, fault)  # type: ignore[arg-type]
    b = backend(llm_server, timeout_s=1.5)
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


def test_schema_refused_falls_back_through_json_object_to_free_text() -> None:
    # "plain": response_format refused with a FastAPI 422 that names the field
    with FakeLLMServer(flavour="plain") as server:
        b = backend(server, logprobs=False)
        req = LLMRequest(messages=REQ.messages, json_schema={"type": "object"})
        resp = asyncio.run(b.complete(req))
        kinds = [(r.body.get("response_format") or {}).get("type") for r in server.chat_requests]
    # json_schema, then json_object with its schema; refused for response_format itself,
    # not for the schema key, so plain json_object is skipped
    assert kinds == ["json_schema", "json_object", None]
    assert "schema" in server.chat_requests[1].body["response_format"]
    assert resp.structured is False and "Overall Scenario Classification" in resp.text
    assert b.capabilities.mode == "text" and resp.attempts == 3 and b.stats.retries == 0
    assert "json_schema refused: HTTP 422" in b.capabilities.notes[0]


def test_llama_cpp_500_naming_the_field_is_a_refusal_not_a_retry() -> None:
    with FakeLLMServer(flavour="llamacpp") as server:
        b = backend(server, model="smollm2")
        req = LLMRequest(messages=REQ.messages, json_schema={"type": "object"})
        resp = asyncio.run(b.complete(req))
        assert [r.status for r in server.chat_requests] == [500, 200]
        # llama.cpp's servers take the schema with json_object and compile it into a grammar
        sent = server.chat_requests[1].body["response_format"]
        assert sent == {"type": "json_object", "schema": {"type": "object"}}
    assert b.capabilities.mode == "json_object_schema" and b.stats.retries == 0
    assert resp.p_anomaly == pytest.approx(0.9) and b.capabilities.logprobs is True


def test_a_bare_500_is_still_retried_not_taken_for_a_refusal(llm_server) -> None:
    llm_server.script("500")
    b = backend(llm_server)
    req = LLMRequest(messages=REQ.messages, json_schema={"type": "object"})
    asyncio.run(b.complete(req))
    assert b.capabilities.mode == "json_schema" and b.stats.retries == 1


def test_a_rendered_request_learns_the_refusal_and_asks_to_be_rendered_again() -> None:
    with FakeLLMServer(flavour="llamacpp") as server:
        b = backend(server, model="smollm2")
        req = LLMRequest(messages=REQ.messages, json_schema={"type": "object"}, mode="json_schema")
        with pytest.raises(FormatRefused) as info:
            asyncio.run(b.complete(req))
        assert info.value.mode == "json_object_schema" and info.value.attempts == 1
        # a request rendered for the old mode is not sent again
        with pytest.raises(FormatRefused):
            asyncio.run(b.complete(req))
        assert len(server.chat_requests) == 1


def test_logprobs_refused_are_dropped_and_logprobs_ignored_are_learned() -> None:
    with FakeLLMServer(flavour="plain") as server:
        b = backend(server, structured="text")
        asyncio.run(b.complete(REQ))
        assert [bool(r.body.get("logprobs")) for r in server.chat_requests] == [True, False]
        assert b.capabilities.logprobs is False
    with FakeLLMServer(flavour="ollama") as server:
        b = backend(server, model="llama3.2:1b", structured="json_object")
        resp = asyncio.run(b.complete(REQ))
        asyncio.run(b.complete(REQ))
        assert [bool(r.body.get("logprobs")) for r in server.chat_requests] == [True, False]
        assert resp.p_anomaly is None and b.capabilities.logprobs is False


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
    (text,) = asyncio.run(_many(b, 1))  # a local server needs no key: no header, no error
    assert "authorization" not in llm_server.chat_requests[-1].headers and "Anomaly" in text


def test_no_key_warns_once_only_for_a_public_endpoint(monkeypatch, caplog) -> None:
    monkeypatch.delenv("LOGSCAN_UNSET_KEY", raising=False)
    for url in ("http://127.0.0.1:8000/v1", "http://10.1.2.3/v1", "http://localhost:1/v1",
                "http://ollama:11434/v1"):  # fmt: skip
        assert (
            OpenAIBackend(base_url=url, model="m", api_key_env="LOGSCAN_UNSET_KEY").warnings == []
        )
    with caplog.at_level("INFO", logger="logscan.llm"):
        b = OpenAIBackend(
            base_url="https://api.example.com/v1", model="m", api_key_env="LOGSCAN_UNSET_KEY"
        )
    assert len(b.warnings) == 1 and "'LOGSCAN_UNSET_KEY'" in b.warnings[0]
    assert len(caplog.records) == 1
    monkeypatch.setenv("LOGSCAN_UNSET_KEY", "sk-x")
    assert (
        OpenAIBackend(
            base_url="https://api.example.com/v1", model="m", api_key_env="LOGSCAN_UNSET_KEY"
        ).warnings
        == []
    )


def test_is_local_url() -> None:
    assert is_local_url("http://127.0.0.1:8080/v1") and is_local_url("http://[::1]:8/v1")
    assert is_local_url("http://192.168.1.20/v1") and is_local_url("http://gpu-box.local/v1")
    assert not is_local_url("https://api.openai.com/v1") and not is_local_url("http://8.8.8.8/v1")


def test_hosted_api_without_key_fails_in_one_line_and_trips_the_breaker(monkeypatch) -> None:
    monkeypatch.delenv("LOGSCAN_HOSTED_KEY", raising=False)
    with FakeLLMServer(flavour="hosted") as server:
        b = backend(
            server, model="gpt-4o-mini", api_key_env="LOGSCAN_HOSTED_KEY", breaker_threshold=2
        )
        for _ in range(2):
            with pytest.raises(
                RequestFailed, match=r"HTTP 401.*'LOGSCAN_HOSTED_KEY' is not set"
            ) as info:
                asyncio.run(b.complete(REQ))
            assert info.value.kind == "auth" and info.value.attempts == 1  # never retried
        with pytest.raises(BreakerOpen, match="HTTP 401"):
            asyncio.run(b.complete(REQ))
        assert len(server.chat_requests) == 2 and b.stats.skipped == 1
        monkeypatch.setenv("LOGSCAN_HOSTED_KEY", "sk-hosted-test-key")
        ok = backend(server, model="gpt-4o-mini", api_key_env="LOGSCAN_HOSTED_KEY")
        assert "Anomaly" in asyncio.run(ok.complete(REQ)).text


def test_unknown_model_is_named_in_the_error() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        b = backend(server, model="qwen-typo")
        with pytest.raises(RequestFailed, match=r"model 'qwen-typo' is not served here") as info:
            asyncio.run(b.complete(REQ))
    assert info.value.kind == "model" and info.value.attempts == 1


def test_connection_refused_opens_the_breaker_within_a_few_attempts() -> None:
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    b = OpenAIBackend(base_url=f"http://127.0.0.1:{port}/v1", model="m", backoff_s=0.01)
    t0 = time.perf_counter()
    with pytest.raises(RequestFailed, match="cannot connect") as info:
        asyncio.run(b.complete(REQ))
    assert info.value.attempts == 3 and b.breaker.is_open and time.perf_counter() - t0 < 2.0
    with pytest.raises(BreakerOpen, match=f"127.0.0.1:{port}/v1: cannot connect"):
        asyncio.run(b.complete(REQ))


def test_logprobs_give_the_anomaly_probability(llm_server) -> None:
    b = backend(llm_server)  # asked for by default, used where the server returns them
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
    with pytest.raises(ConfigError, match="structured must be one of"):
        OpenAIBackend(model="m", structured="xml")


def test_retry_after_parsing() -> None:
    assert retry_after_s("2.5") == 2.5
    assert retry_after_s(None) is None and retry_after_s("soon") is None
    assert retry_after_s("Wed, 21 Oct 2015 07:28:00 GMT") == 0.0


def test_models_endpoint_is_served(llm_server) -> None:
    import httpx

    data = httpx.get(f"{llm_server.base_url}/models").json()
    assert data["data"][0]["id"] == "fake-llm"


def test_chat_and_label_scoring_share_one_transport(monkeypatch: pytest.MonkeyPatch) -> None:
    # one pooled client, one set of counters, one breaker for the endpoint, whoever asks
    monkeypatch.setenv("LOGSCAN_TRANSPORT_KEY", "sk-transport-1")
    with FakeLLMServer(flavour="vllm") as server:
        b = OpenAIBackend(
            base_url=server.base_url,
            model=server.flavour.models[0],
            api_key_env="LOGSCAN_TRANSPORT_KEY",
            logprobs=True,
        )

        async def chat_then_score() -> tuple[object, object, object]:
            try:
                await b.complete(REQ)
                client = b.transport.client()
                method = await b.ensure_scoring()
                score = await b.score(REQ.messages, "Overall: ", ("Anomaly", "Normal"))
                return client, b.transport.client(), (method, score)
            finally:
                await b.aclose()

        before, after, (method, score) = asyncio.run(chat_then_score())
        assert before is after and method == "chat_continue" and score.error == ""
        sent = server.chat_requests
        assert len(sent) >= 3 and b.stats is b.transport.stats
        assert b.stats.attempts == len(sent) and b.breaker is b.transport.breaker
        assert all(r.headers.get("authorization") == "Bearer sk-transport-1" for r in sent)
