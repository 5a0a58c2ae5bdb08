"""A keyword "LLM" backend: anomaly when the scene names a word of ``[llm.keyword] words``."""

from dataclasses import dataclass
from typing import ClassVar

from logscan.llm.base import LLMRequest, LLMResponse


@dataclass(frozen=True)
class KeywordOptions:  # the [llm.keyword] table, checked when the config is loaded
    words: tuple[str, ...] = ("on a billboard",)
    model: str = "keywords-v1"


class KeywordBackend:
    name: ClassVar[str] = "keyword"
    remote = embedded = scores_labels = supports_prefix_cache = False  # capabilities
    model_option, Options, requires = "model", KeywordOptions, ()

    def __init__(self, opts: KeywordOptions) -> None:
        self.opts, self.model, self.fingerprint = opts, opts.model, {"words": opts.words}

    @classmethod
    def from_config(cls, section):  # section: the [llm] LLMConfig
        return cls(section.plugin_options(cls.name))

    async def complete(self, request: LLMRequest) -> LLMResponse:
        scene = request.messages[-1]["content"].rpartition("<scene>")[2].lower()
        hit = any(word in scene for word in self.opts.words)
        label = "Anomaly" if hit else "Normal"
        return LLMResponse(f"Overall Scenario Classification: {label}", float(hit), self.model)

    async def aclose(self) -> None:
        pass
