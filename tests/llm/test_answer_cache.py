"""The answer cache's key and entry (``llm.answer_cache``)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

from logscan.llm.answer_cache import StoredAnswer, answer_key
from logscan.llm.base import LLMRequest
from logscan.llm.prompts import VERDICT_SCHEMA, bounded_schema


class _Backend:
    name = "openai"
    model = "m"
    fingerprint: ClassVar[dict[str, Any]] = {"base_url": "http://127.0.0.1:9/v1", "model": "m"}


REQ = LLMRequest(
    messages=({"role": "user", "content": "- stop sign on a billboard"},),
    temperature=0.0,
    max_tokens=256,
    seed=0,
    json_schema=VERDICT_SCHEMA,
    mode="json_schema",
)


def test_the_key_changes_with_what_shapes_the_answer_and_nothing_else() -> None:
    b = _Backend()
    key = answer_key(b, "tpl", REQ, 0, False)
    assert key == answer_key(b, "tpl", REQ, 0, False)
    others = {
        answer_key(b, "tpl2", REQ, 0, False),
        answer_key(b, "tpl", REQ, 1, False),
        answer_key(b, "tpl", REQ, 0, True),
        answer_key(b, "tpl", replace(REQ, max_tokens=99), 0, False),
        answer_key(b, "tpl", replace(REQ, mode="text", json_schema=None), 0, False),
    }
    assert key not in others and len(others) == 5
    # a grammar's bounds shape the answer: two bounds, two keys; other modes ignore them
    grammar = replace(REQ, mode="json_object_schema")
    a, c = (replace(grammar, json_schema=bounded_schema(n, 256)) for n in (2, 9))
    assert answer_key(b, "tpl", a, 0, False) != answer_key(b, "tpl", c, 0, False)
    assert answer_key(b, "tpl", replace(REQ, json_schema=bounded_schema(2, 256)), 0, False) == key


def test_an_entry_round_trips_and_keeps_a_scored_label_only_where_scored() -> None:
    written = StoredAnswer('{"overall": "anomaly"}', 0.9, "m")
    assert written.entry() == {"text": '{"overall": "anomaly"}', "p_anomaly": 0.9, "model": "m"}
    scored = StoredAnswer("rambling", 0.2, "m", "chat_continue", "normal")
    assert scored.entry()["label"] == "normal"
    for s in (written, scored):
        assert StoredAnswer.from_entry(s.entry()) == s
    # an old entry without the optional keys reads with their defaults
    assert StoredAnswer.from_entry({"text": "x"}) == StoredAnswer("x", None, "")
