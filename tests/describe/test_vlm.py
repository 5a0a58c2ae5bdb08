"""The vlm describer against the loopback OpenAI-compatible server."""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest

from logscan.describe import DescribeContext, VLMDescriber
from logscan.describe.vlm import parse_vlm_objects
from logscan.errors import DescribeError
from logscan.records import Frame, LogInfo

CTX = DescribeContext(LogInfo("a.mcap", "mcap-ros2", 0, 1, ()))


def frames(n: int) -> list[Frame]:
    img = np.zeros((16, 24, 3), np.uint8)
    img[:, :, 0] = 200
    return [Frame("a.mcap", "/cam", i, img, f"d{i}") for i in range(n)]


def test_vlm_sends_the_image_and_parses_json_objects(llm_server, monkeypatch) -> None:
    answer = {"objects": [{"label": "stop sign", "predicate": "on a billboard"}, {"label": "car"}]}
    llm_server.responder = lambda body: "```json\n" + json.dumps(answer) + "\n```"
    monkeypatch.setenv("VLM_TEST_KEY", "sk-vlm-secret")
    d = VLMDescriber(
        base_url=llm_server.base_url, model="vision", api_key_env="VLM_TEST_KEY", concurrency=2
    )
    out = d.describe(frames(3), CTX)
    assert [x.lines for x in out] == [("stop sign on a billboard", "car")] * 3
    assert [x.t_ns for x in out] == [0, 1, 2]
    req = llm_server.chat_requests[0]
    assert req.headers["authorization"] == "Bearer sk-vlm-secret"
    part = req.body["messages"][0]["content"][1]
    assert part["type"] == "image_url"
    raw = base64.b64decode(part["image_url"]["url"].split(",", 1)[1])
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (16, 24, 3) and img[0, 0, 2] > 150  # red channel survives (RGB -> BGR)


def test_vlm_server_error_raises_describe_error(llm_server) -> None:
    llm_server.script("500")
    d = VLMDescriber(base_url=llm_server.base_url, model="vision")
    with pytest.raises(DescribeError, match="vlm request for frame 0 failed"):
        d.describe(frames(1), CTX)


def test_vlm_requires_model_and_key_env() -> None:
    with pytest.raises(DescribeError, match="option 'model'"):
        VLMDescriber()
    d = VLMDescriber(model="m", api_key_env="LOGSCAN_SURELY_UNSET_VAR")
    with pytest.raises(DescribeError, match="'LOGSCAN_SURELY_UNSET_VAR'"):
        d.describe(frames(1), CTX)


def test_parse_vlm_objects_accepts_bullets() -> None:
    assert [o.label for o in parse_vlm_objects("Objects:\n- a car on the road\n2) a tree")] == [
        "a car on the road",
        "a tree",
    ]
    assert parse_vlm_objects("nothing here") == ()
