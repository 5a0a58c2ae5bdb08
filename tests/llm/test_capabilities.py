"""Reading refusals whatever their status, the mode ladder, the cached record and its TTL."""

from __future__ import annotations

import json
import time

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
    assert down is not None and down.mode == "json_object_schema" and down.source == "refusal"
    bare = down.downgraded("HTTP 400: unrecognized request argument 'schema'")
    assert bare is not None and bare.mode == "json_object"
    # refused for anything but the schema key: plain json_object would be refused alike
    skip = down.downgraded("HTTP 422: response_format: extra fields not permitted")
    assert skip is not None and skip.mode == "text"
    text = bare.downgraded("HTTP 400")
    assert text is not None and text.mode == "text" and len(text.notes) == 3
    assert text.downgraded("again") is None


def test_record_round_trips_through_json_and_expires() -> None:
    caps = Capabilities(mode="json_object", logprobs=True, source="response", learned_at=1000.0)
    back = Capabilities.from_json(json.loads(json.dumps(caps.to_json())))
    assert back == caps
    assert back.fresh(900, now=1899.0) and not back.fresh(900, now=1901.0)
    assert Capabilities.from_json({"mode": "xml"}) is None
    assert caps.summary()["response_format"] == "json_object"


def test_label_scoring_method_round_trips_and_an_unknown_one_is_dropped() -> None:
    caps = Capabilities(mode="json_object", logprobs=True, scoring="completions", learned_at=5.0)
    back = Capabilities.from_json(json.loads(json.dumps(caps.to_json())))
    assert back == caps and back.summary()["label_scoring"] == "completions"
    bad = Capabilities.from_json({**caps.to_json(), "scoring": "telepathy"})
    assert bad is not None and bad.scoring is None  # probed again


def test_recalled_capabilities_are_stored_again_only_when_something_was_added(tmp_path) -> None:
    from dataclasses import replace

    from logscan.cache import Cache
    from logscan.llm import OpenAIBackend
    from logscan.llm.capabilities import recall, remember

    cache = Cache(tmp_path / "c.sqlite")
    first = OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m")
    first.adopt(Capabilities(mode="text", logprobs=True, learned_at=time.time()))
    remember(cache, first, None)
    again = OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m")
    seen = recall(cache, again, 900.0)
    assert seen is not None and again.capabilities.source == "cache"
    writes = []
    put = cache.put_json
    cache.put_json = lambda *a: (writes.append(a), put(*a))[1]  # type: ignore[method-assign]
    remember(cache, again, seen)  # nothing new: not written
    assert writes == []
    again.adopt(replace(again.capabilities, scoring="none"))
    remember(cache, again, seen)
    assert len(writes) == 1
    third = OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m")
    recall(cache, third, 900.0)
    assert third.capabilities.scoring == "none"
