"""The ``vlm`` describer: a vision-language model over the OpenAI-compatible chat API.

Each frame is sent as an image part (JPEG data URL) with an instruction to
list the objects a driver or robot would notice, each with where it is — the
paper's outlook of giving the monitor multimodal context. The answer (JSON,
else ``- object`` lines) becomes the scene description. The API key is read
from the environment variable named by ``api_key_env`` at request time only.
"""

from __future__ import annotations

import base64
import json
import os
import re
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, ClassVar

import cv2
import httpx

from logscan.cache import make_key
from logscan.describe.base import DescribeContext, check_lengths, clean_text, model_links
from logscan.describe.options import VLMOptions
from logscan.errors import DescribeError
from logscan.records import Frame, LogInfo, PerceptionLink, SceneDescription, SceneObject
from logscan.registry import check_required

if TYPE_CHECKING:
    from logscan.sections import DescribeConfig


DEFAULT_INSTRUCTION = (
    "List the objects in this camera image that matter to the robot, each with a short "
    "phrase saying where it is or what it is on (for example 'on the road', 'on a billboard'). "
    'Answer only JSON: {"objects": [{"label": "...", "predicate": "..."}]}.'
)

_LINE = re.compile(r"^\s*(?:[-*\u2022]|\d+[.)])\s*(.+?)\s*$")


def jpeg_data_url(frame: Frame, quality: int = 85) -> str:
    """The frame as a ``data:image/jpeg;base64`` URL (its logged JPEG bytes when it has them)."""
    if frame.encoded is not None and frame.encoded_format == "jpeg":
        data = frame.encoded
    else:
        ok, buf = cv2.imencode(
            ".jpg",
            cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, quality],
        )
        if not ok:
            raise DescribeError(f"{frame.log!r}: cannot JPEG-encode frame at {frame.t_ns} ns")
        data = buf.tobytes()
    return "data:image/jpeg;base64," + base64.b64encode(data).decode()


def parse_vlm_objects(text: str) -> tuple[SceneObject, ...]:
    """Objects from a VLM answer: a JSON ``{"objects": [...]}`` (fenced or not), else bullets."""
    body = text.strip()
    fence = re.search(r"```(?:json)?\s*(.*?)```", body, re.DOTALL)
    if fence:
        body = fence.group(1).strip()
    start = body.find("{")
    end = body.rfind("}")
    if start >= 0 and end > start:
        try:
            data = json.loads(body[start : end + 1])
        except json.JSONDecodeError:
            data = None
        if isinstance(data, dict) and isinstance(data.get("objects"), list):
            objs = []
            for o in data["objects"]:
                if isinstance(o, str) and clean_text(o):
                    objs.append(SceneObject(clean_text(o)))
                elif isinstance(o, dict) and clean_text(o.get("label", "")):
                    objs.append(
                        SceneObject(clean_text(o["label"]), clean_text(o.get("predicate", "")))
                    )
            return tuple(objs)
    lines = [_LINE.match(line) for line in text.splitlines()]
    return tuple(SceneObject(clean_text(m.group(1))) for m in lines if m and clean_text(m.group(1)))


class VLMDescriber:
    """Ask an OpenAI-compatible vision-language model to describe each frame."""

    name: ClassVar[str] = "vlm"
    #: Each frame is a model call: the scan caches descriptions by frame digest.
    expensive: ClassVar[bool] = True
    needs_images: ClassVar[bool] = True
    Options: ClassVar[type[VLMOptions]] = VLMOptions

    @classmethod
    def from_config(cls, section: DescribeConfig) -> VLMDescriber:
        """The describer ``[describe.vlm]`` describes."""
        opts: VLMOptions = section.plugin_options(cls.name)
        check_required(opts, f"describer {cls.name!r}", f"[describe.{cls.name}]")
        return cls(
            base_url=opts.base_url,
            model=opts.model,
            api_key_env=opts.api_key_env or None,
            instruction=opts.instruction or DEFAULT_INSTRUCTION,
            timeout_s=opts.timeout_s,
            max_tokens=opts.max_tokens,
            concurrency=opts.concurrency,
        )

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000/v1",
        model: str = "",
        api_key_env: str | None = None,
        instruction: str = DEFAULT_INSTRUCTION,
        timeout_s: float = 120.0,
        max_tokens: int = 400,
        concurrency: int = 4,
    ) -> None:
        if not model:
            raise DescribeError("vlm describer needs option 'model' (the served model name)")
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.api_key_env = api_key_env
        self.instruction = instruction
        self.timeout_s = timeout_s
        self.max_tokens = max_tokens
        self.concurrency = max(1, int(concurrency))

    @property
    def fingerprint(self) -> str:
        """What the descriptions depend on (never the key): endpoint, model, instruction."""
        return make_key(self.name, self.base_url, self.model, self.instruction, self.max_tokens)

    def _headers(self) -> dict[str, str]:
        if not self.api_key_env:
            return {}
        key = os.environ.get(self.api_key_env)
        if not key:
            raise DescribeError(
                f"vlm: environment variable {self.api_key_env!r} (option 'api_key_env') is not set"
            )
        return {"Authorization": f"Bearer {key}"}

    def _one(self, client: httpx.Client, frame: Frame) -> SceneDescription:
        body: dict[str, Any] = {
            "model": self.model,
            "temperature": 0.0,
            "max_tokens": self.max_tokens,
            "messages": [
                {
                    "role": "user",
                    "content": [
                        {"type": "text", "text": self.instruction},
                        {"type": "image_url", "image_url": {"url": jpeg_data_url(frame)}},
                    ],
                }
            ],
        }
        url = f"{self.base_url}/chat/completions"
        try:
            resp = client.post(url, json=body, headers=self._headers())
            resp.raise_for_status()
            text = resp.json()["choices"][0]["message"]["content"] or ""
        except (httpx.HTTPError, KeyError, IndexError, TypeError, ValueError) as err:
            raise DescribeError(
                f"{url!r}: vlm request for frame {frame.t_ns} failed: {err}"
            ) from err
        objects = parse_vlm_objects(text)
        # the model answered: no objects is an observed empty scene
        return SceneDescription(
            objects, self.name, {}, frame.t_ns, state="described" if objects else "empty"
        )

    def needed_topics(self, info: LogInfo) -> list[str]:
        """Pixels only: no topic besides the cameras."""
        return []

    def links(self, context: DescribeContext) -> tuple[PerceptionLink, ...]:
        """Every camera is described from its pixels by this model."""
        return model_links(context.info, self.name)

    def describe(self, frames: Sequence[Frame], context: DescribeContext) -> list[SceneDescription]:
        """Describe every frame (``concurrency`` requests at a time)."""
        limits = httpx.Limits(max_connections=self.concurrency)
        with (
            httpx.Client(timeout=self.timeout_s, limits=limits) as client,
            ThreadPoolExecutor(self.concurrency) as pool,
        ):
            out = list(pool.map(lambda f: self._one(client, f), frames))
        check_lengths(self.name, frames, out)
        return out


__all__ = ["DEFAULT_INSTRUCTION", "VLMDescriber", "jpeg_data_url", "parse_vlm_objects"]
