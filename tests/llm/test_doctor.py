"""``check_endpoint`` (the doctor behind ``logscan llm check``) against the server flavours."""

from __future__ import annotations

import asyncio
import socket

import pytest
from fakeserver import FLAVOURS, FakeLLMServer

from logscan.llm.doctor import check_endpoint
from logscan.llm.prompts import VERDICT_SCHEMA


def check(server: FakeLLMServer, model: str = "", **kw: object):
    return asyncio.run(check_endpoint(server.base_url, model, timeout_s=10, **kw))  # type: ignore[arg-type]


def test_llama_cpp_like_server_json_object_schema_with_logprobs() -> None:
    with FakeLLMServer(flavour="llamacpp") as server:
        report = check(server)  # the only served model is picked
        sent = [(r.body or {}).get("response_format") for r in server.requests if r.body]
    assert report.ok and report.model == "smollm2" and report.models == ["smollm2"]
    modes = {m.mode: m for m in report.modes}
    assert not modes["json_schema"].accepted and "HTTP 500" in modes["json_schema"].error
    # llama.cpp's form: json_object with the schema, which its servers compile to a grammar,
    # bounded so that the answer ends within max_tokens: at most one entry per scene object
    grammars = [f["schema"] for f in sent if f and "schema" in f]
    assert grammars and all(g["required"] == VERDICT_SCHEMA["required"] for g in grammars)
    assert grammars[0]["properties"]["objects"]["maxItems"] >= 1
    assert modes["json_object_schema"].readable and modes["json_object_schema"].logprobs
    assert modes["json_object_schema"].label == "anomaly" and modes["json_object"].readable
    assert modes["text"].readable
    assert report.best is not None and report.best.mode == "json_object_schema"
    assert 'structured = "json_object_schema"' in report.config_toml()
    assert "logprobs = true" in report.config_toml() and report.n is False


def test_ollama_like_server_has_no_logprobs_and_plain_has_no_n() -> None:
    with FakeLLMServer(flavour="ollama") as server:
        report = check(server, "llama3.2:1b")
    assert report.ok and report.best is not None and report.best.logprobs is False
    with FakeLLMServer(flavour="plain") as server:
        report = check(server)
    assert report.ok and report.best is not None and report.best.mode == "text"
    assert report.n is False


def test_hosted_api_needs_the_key(monkeypatch) -> None:
    monkeypatch.delenv("LOGSCAN_DOCTOR_KEY", raising=False)
    with FakeLLMServer(flavour="hosted") as server:
        report = check(server, api_key_env="LOGSCAN_DOCTOR_KEY")
        assert (
            not report.ok and "HTTP 401" in report.reason and "LOGSCAN_DOCTOR_KEY" in report.reason
        )
        monkeypatch.setenv("LOGSCAN_DOCTOR_KEY", FLAVOURS["hosted"].key or "")
        good = check(server, api_key_env="LOGSCAN_DOCTOR_KEY")
        assert "sk-hosted" not in str(good.as_dict())
    assert good.ok and good.best is not None and good.best.mode == "json_schema"
    assert 'api_key_env = "LOGSCAN_DOCTOR_KEY"' in good.config_toml()


def test_wrong_model_and_nothing_listening_fail_with_the_reason() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        report = check(server, "qwen2.5-7b")
    assert not report.ok and "not served here" in report.reason
    assert any("Qwen/Qwen2.5-7B-Instruct" in n for n in report.notes)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    report = asyncio.run(check_endpoint(f"http://127.0.0.1:{port}/v1", "m", timeout_s=5))
    assert not report.ok and "cannot connect" in report.reason


def test_several_models_and_no_choice_asks_for_one() -> None:
    from fakeserver import Flavour

    with FakeLLMServer(flavour=Flavour(models=("a", "b"))) as server:
        report = check(server)
    assert not report.ok and "--model" in report.reason and "a, b" in report.reason


def test_label_scoring_is_probed_and_reported_and_serves_when_answers_are_unreadable() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        report = check(server)
    assert report.scoring == "chat_continue" and report.scoring_p is not None
    assert report.scoring_p > 0.5  # the check scene holds a billboard stop sign
    assert "scored from its logprobs (chat_continue)" in report.config_toml()
    with FakeLLMServer(flavour="ollama") as server:  # no logprobs: nothing to probe
        assert check(server, "llama3.2:1b").scoring is None
    # llama-cpp-python and a model whose answers never read: the label still can be scored
    with FakeLLMServer(flavour="llamacpp", responder=lambda body: "no idea") as server:
        report = check(server)
    assert report.best is None and report.scoring == "completions"
    assert report.ok and report.as_dict()["label_scoring"] == "completions"
    assert 'structured = "json_object_schema"' in report.config_toml()  # accepted, logprobs
    assert any("chat_continue: the prefill was not continued" in n for n in report.scoring_notes)


@pytest.mark.parametrize(
    ("kw", "slots", "capacity"),
    [
        ({"slots": 1, "props": True}, 1, 1),
        ({"slots": 1}, None, 1),
        ({}, None, 2),
        ({"slots": 1, "interrupt": True}, None, 1),
    ],
    ids=["llama.cpp-slots", "one-at-a-time", "keeps-up", "llama-cpp-python-cuts-short"],
)
def test_doctor_reports_slots_or_measured_capacity_ttft_and_tokens_per_s(
    kw: dict[str, object], slots: int | None, capacity: int
) -> None:
    with FakeLLMServer(latency_s=0.6, ttft_s=0.05, **kw) as server:  # type: ignore[arg-type]
        report = check(server)
    assert report.ok and report.slots == slots and report.capacity == capacity
    assert report.ttft_s is not None and report.ttft_s < 0.6
    assert report.tokens_per_s is not None and report.tokens_per_s > 0
    assert report.concurrency.startswith("1 (" if capacity == 1 else "adaptive: from 1")
    assert report.as_dict()["capacity"] == capacity
    # a server that cuts the first answer short when a second arrives has said its capacity
    cut = any("cut an answer short" in n for n in report.notes)
    assert cut == bool(kw.get("interrupt"))
    assert not any(n.startswith("capacity not measured") for n in report.notes)
