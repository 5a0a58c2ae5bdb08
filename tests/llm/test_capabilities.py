"""Reading refusals whatever their status, the mode ladder, the cached record and its TTL."""

from __future__ import annotations

import json

from fakeserver import FLAVOURS

from logscan.llm.capabilities import Capabilities, refused_field

SENT = {"response_format": {"type": "json_schema"}, "logprobs": True, "top_logprobs": 5}


def test_refusals_of_real_server_families_name_the_field() -> None:
    for name in ("llamacpp", "ollama", "plain"):
        status, body = FLAVOURS[name].format_refusal
        assert (
            refused_field(status, body.replace("{type}", "json_schema"), SENT) == "response_format"
        )
    status, body = FLAVOURS["plain"].logprobs_refusal
    assert refused_field(status, body, {"logprobs": True}) == "logprobs"
    assert refused_field(400, '{"error": "n must be 1"}', {"n": 2}) == "n"


def test_faults_that_name_no_field_or_a_field_not_sent_are_not_refusals() -> None:
    assert refused_field(500, '{"error": {"message": "internal error"}}', SENT) is None
    assert refused_field(503, "response_format overloaded", SENT) is None  # not a refusal status
    assert refused_field(400, "response_format unsupported", {"logprobs": True}) is None
    assert refused_field(400, "", SENT) is None


def test_the_mode_ladder_ends_at_free_text_and_keeps_its_reasons() -> None:
    caps = Capabilities()
    down = caps.downgraded("HTTP 500: json_schema")
    assert down is not None and down.mode == "json_object" and down.source == "refusal"
    text = down.downgraded("HTTP 400")
    assert text is not None and text.mode == "text" and len(text.notes) == 2
    assert text.downgraded("again") is None


def test_record_round_trips_through_json_and_expires() -> None:
    caps = Capabilities(mode="json_object", logprobs=True, source="response", learned_at=1000.0)
    back = Capabilities.from_json(json.loads(json.dumps(caps.to_json())))
    assert back == caps
    assert back.fresh(900, now=1899.0) and not back.fresh(900, now=1901.0)
    assert Capabilities.from_json({"mode": "xml"}) is None
    assert caps.summary()["response_format"] == "json_object"
