"""Label scoring from logprobs: reading the label token, and the monitor over loopback servers.

The fake servers (tests/llm/fakeserver.py) answer a prefilled request with one
token and its ``top_logprobs`` in the OpenAI shapes: chat (``logprobs.content``)
where the flavour continues a final assistant message (vLLM with
``continue_final_message``), completions (``logprobs: k``, a dict per token)
where it serves ``/v1/completions`` with a ChatML vocabulary (llama-cpp-python).
"""

from __future__ import annotations

import math

import pytest
from fakeserver import Behaviour, FakeLLMServer

from logscan.cache import Cache
from logscan.llm import Monitor, OpenAIBackend
from logscan.llm.label_scoring import first_token_top, label_side, prefill_for, read_label
from logscan.records import SceneDescription, SceneObject

BILLBOARD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("stop sign", "on a billboard")), "annotations"
)
ROAD = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("tree", "near the road")), "annotations"
)
PREFIX = "Overall Scenario Classification:"
UNREADABLE = "I think the scene is fine but I am not sure"


def test_label_tokens_match_case_space_and_first_subword_only() -> None:
    for tok in (" An", "an", " AN", " Anomaly", "Anomaly.", " anomaly"):
        assert label_side(tok, "Anomaly", "Normal") == 1, tok
    for tok in (" Normal", "normal", " No", " NORMAL,"):
        assert label_side(tok, "Anomaly", "Normal") == -1, tok
    for tok in (" A", "\n", " The", " Abnormal", " Non", "", " "):  # one letter is not a label
        assert label_side(tok, "Anomaly", "Normal") == 0, tok
    assert label_side(" yes", "yes", "no") == 1 and label_side("No", "yes", "no") == -1


def test_read_label_renormalises_both_labels_and_says_when_neither_is_there() -> None:
    top = [("\n", math.log(0.5)), (" An", math.log(0.1)), (" an", math.log(0.05)),
           (" Normal", math.log(0.15)), (" The", math.log(0.2))]  # fmt: skip
    assert read_label(top, ("Anomaly", "Normal")) == pytest.approx(0.15 / 0.30)
    assert read_label([("\n", -0.1), (" The", -2.0)], ("Anomaly", "Normal")) is None
    # the chosen token listed again among the alternatives counts once
    assert (
        read_label([(" Normal", -1.0), (" Normal", -1.0), (" An", -1.0)], ("Anomaly", "Normal"))
        == 0.5
    )


def test_first_token_top_reads_the_chat_and_the_completions_shapes() -> None:
    chat = {"choices": [{"logprobs": {"content": [{"token": " An", "logprob": -0.5,
            "top_logprobs": [{"token": " An", "logprob": -0.5}, {"token": " Normal", "logprob": -1.2}]}]}}]}  # fmt: skip
    assert first_token_top(chat, "chat") == [(" An", -0.5), (" An", -0.5), (" Normal", -1.2)]
    comp = {"choices": [{"text": " An", "logprobs": {"tokens": [" An"], "token_logprobs": [-0.5],
            "top_logprobs": [{" An": -0.5, "\n": -2.0}]}}]}  # fmt: skip
    assert first_token_top(comp, "completions") == [(" An", -0.5), (" An", -0.5), ("\n", -2.0)]
    assert first_token_top({"choices": [{"logprobs": None}]}, "chat") == []


def test_prefill_cuts_at_the_label_marker_or_appends_the_label_line() -> None:
    text = "stop sign:\nClassification: Anomaly.\nOverall Scenario Classification: Normal."
    assert prefill_for(text, PREFIX, ("Anomaly", "Normal")) == (
        "stop sign:\nClassification: Anomaly.\nOverall Scenario Classification:",
        ("Anomaly", "Normal"),
    )
    js = '{"objects": [], "overall": "normal"}'
    assert prefill_for(js, PREFIX, ("Anomaly", "Normal")) == (
        '{"objects": [], "overall": "',
        ("anomaly", "normal"),
    )
    assert (
        prefill_for(UNREADABLE + "  ", PREFIX, ("Anomaly", "Normal"))[0]
        == f"{UNREADABLE}\n{PREFIX}"
    )
    assert prefill_for("", PREFIX, ("yes", "no")) == (PREFIX, ("yes", "no"))


def _monitor(server: FakeLLMServer, cache: Cache | None = None, **kw: object) -> Monitor:
    backend = OpenAIBackend(
        base_url=server.base_url,
        model=server.flavour.models[0],
        backoff_s=0.01,
        **kw,  # type: ignore[arg-type]
    )
    return Monitor(backend, cache=cache)


def _unreadable(server: FakeLLMServer, n: int) -> None:
    server.script(*[Behaviour("text", content=UNREADABLE) for _ in range(n)])


def test_vllm_like_server_scores_unreadable_answers_by_chat_prefill(tmp_path) -> None:
    cache = Cache(tmp_path / "c.sqlite")
    with FakeLLMServer(flavour="vllm") as server:
        _unreadable(server, 2)
        m = _monitor(server, cache)
        bad, ok = m.judge([BILLBOARD, ROAD])
        assert (bad.label, ok.label) == ("anomaly", "normal"), (bad.error, ok.error)
        assert bad.score == pytest.approx(0.9) and ok.score == pytest.approx(0.2)
        assert "scored from the label logprobs (chat_continue)" in bad.raw
        caps = m.capabilities()
        assert caps["label_scoring"] == "chat_continue" and caps["label_scored"] == 2
        score_reqs = [
            r.body for r in server.chat_requests if r.body["messages"][-1]["role"] == "assistant"
        ]
        probe, *scoring = score_reqs
        assert probe["messages"][-1]["content"].endswith("i j") and len(scoring) == 2
        for body in scoring:
            assert (
                body["max_tokens"] == 1 and body["logprobs"] is True and body["top_logprobs"] == 20
            )
            assert body["continue_final_message"] is True and body["add_generation_prompt"] is False
            assert body["messages"][-1]["content"] == f"{UNREADABLE}\n{PREFIX}"
        assert m.stats.requests == len(server.chat_requests) and m.stats.undetermined == 0
        # a rescan: the scored verdicts and the learned method come from the cache
        server.reset()
        again = _monitor(server, cache)
        assert [(v.label, v.score) for v in again.judge([BILLBOARD, ROAD])] == [
            ("anomaly", pytest.approx(0.9)), ("normal", pytest.approx(0.2))]  # fmt: skip
        assert server.requests == [] and again.stats.cache_hits == 2
        again.judge([SceneDescription((SceneObject("balloon", "floating"),), "x")])
        assert again.stats.probe_requests == 0  # the method was remembered


def test_llamacpp_like_server_scores_by_chatml_completions_and_keeps_written_reasons() -> None:
    # an answer cut off before its overall line: the per-object block it wrote is kept
    partial = "stop sign:\n1. Is this an everyday sight? No.\nClassification: Anomaly.\ncar:\n"
    with FakeLLMServer(flavour="llamacpp") as server:
        server.script(Behaviour("text", content=partial), Behaviour("text", content=UNREADABLE))
        m = _monitor(server)
        (bad,) = m.judge([BILLBOARD])  # one at a time: the scripted answers go in this order
        (ok,) = m.judge([ROAD])
        assert (bad.label, ok.label) == ("anomaly", "normal"), (bad.error, ok.error)
        assert [(o.object, o.anomaly) for o in bad.objects] == [("stop sign", True)]
        assert m.capabilities()["label_scoring"] == "completions"
        comps = [r.body for r in server.requests if r.path == "/v1/completions"]
        _, *scoring = comps  # the chat probe was answered with a new turn: not continued
        assert len(scoring) == 2 and all(
            b["max_tokens"] == 1 and b["logprobs"] == 20 for b in scoring
        )
        assert scoring[1]["prompt"].endswith(f"<|im_start|>assistant\n{UNREADABLE}\n{PREFIX}")
        assert "<|im_start|>system\n" in scoring[1]["prompt"]
        notes = " ".join(m.capabilities()["notes"])
        assert "chat_continue: the prefill was not continued" in notes


@pytest.mark.parametrize("flavour", ["ollama", "plain"])
def test_servers_without_logprobs_fall_back_to_parsing_without_probing(flavour: str) -> None:
    with FakeLLMServer(flavour=flavour) as server:
        _unreadable(server, 1)
        m = _monitor(server)
        (bad,) = m.judge([BILLBOARD])
        (ok,) = m.judge([ROAD])
        assert bad.label == "undetermined" and bad.score is None
        assert ok.label == "normal"  # parsed from its own answer
        assert m.capabilities()["label_scoring"] == "none" and m.stats.probe_requests == 0
        assert not [
            r for r in server.chat_requests if r.body["messages"][-1]["role"] == "assistant"
        ]


def test_label_outside_top_k_is_counted_not_taken_for_normal() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        server.label_in_top_k = False
        # unreadable: undetermined, with the reason; readable but no label in its own stream
        # ("Anomalous" is not a label token): the written label, counted all the same
        server.script(
            Behaviour("text", content=UNREADABLE),
            Behaviour(
                "text", content=f"stop sign:\nClassification: Anomalous.\n{PREFIX} Anomalous."
            ),
        )
        m = _monitor(server, structured="text")
        unread, written = m.judge([BILLBOARD, ROAD])
        assert unread.label == "undetermined" and unread.score is None
        assert (
            "could not be parsed" in unread.error
            and "neither 'Anomaly' nor 'Normal'" in unread.error
        )
        assert written.label == "anomaly" and written.score == 1.0  # the vote, not a probability
        assert m.stats.label_outside_top_k == 2 and m.stats.label_scored == 0
        assert m.capabilities()["label_outside_top_k"] == 2


def test_a_new_turn_that_goes_on_with_the_alphabet_is_not_taken_for_a_continuation() -> None:
    import asyncio

    from logscan.llm.label_scoring import probe_scoring

    async def probe(server: FakeLLMServer) -> tuple[str, list[str]]:
        model = server.flavour.models[0]
        backend = OpenAIBackend(base_url=server.base_url, model=model, logprobs=True)
        try:
            return await probe_scoring(backend.transport, backend.model)
        finally:
            await backend.aclose()

    # a hosted-like server: a fresh assistant message "k l m n o" starts with "k", no space
    with FakeLLMServer(responder=lambda body: "k l m n o") as server:
        method, notes = asyncio.run(probe(server))
    assert method == "none" and "next token 'k'" in notes[0]
    with FakeLLMServer(flavour="vllm") as server:  # continued: " k", with its space
        assert asyncio.run(probe(server))[0] == "chat_continue"
