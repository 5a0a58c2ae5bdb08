"""The option tables of the built-in describers: ``[describe.annotations]``, ``[describe.owlvit]``,
``[describe.vlm]``.

Each describer class names its table type (``Options``); ``config.py`` builds the
table of every describer a config mentions and hands it only to that describer.
Nothing heavy is imported here (no model, no image library).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from logscan.errors import ConfigError, DescribeError

#: How frames are matched to perception messages.
MATCH_MODES = ("auto", "stamp", "log_time")


@dataclass(frozen=True)
class AnnotationsOptions:
    """``[describe.annotations]``: describe frames from the perception the robot logged."""

    required: ClassVar[tuple[str, ...]] = ()

    #: Perception topic; empty = per camera its own exact (non-"noisy") perception;
    #: ``/perception/{camera}/scene`` names one per camera.
    topic: str = ""
    #: Largest offset of a perception match; 0 = derived per camera from the log.
    tolerance_ms: float = 0.0
    #: ``auto`` (stamps when most messages carry one), ``stamp`` or ``log_time``.
    match: str = "auto"
    #: Label map for numeric class ids: one name per line or ``id name`` pairs.
    labels: str = ""
    #: The instruction topic of manipulation logs; empty = the ``task`` role.
    task_topic: str = ""
    #: ``[describe.annotations.json]``: dotted paths of JSON perception fields.
    json: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.tolerance_ms, bool) or self.tolerance_ms < 0:
            raise ConfigError(
                f"tolerance_ms must be >= 0 (0 = from the log), got {self.tolerance_ms!r}"
            )
        if self.match not in MATCH_MODES:
            raise ConfigError(f"match must be {', '.join(MATCH_MODES)}, got {self.match!r}")
        if self.labels and not Path(self.labels).is_file():
            raise ConfigError(f"labels {self.labels!r}: no such labels file")
        if not isinstance(self.json, Mapping):
            raise ConfigError(f"json must be a table, got {self.json!r}")
        if not self.json:
            return
        from logscan.describe.fields import JsonMap

        try:
            JsonMap.from_mapping(self.json)
        except DescribeError as err:
            raise ConfigError(str(err)) from err


@dataclass(frozen=True)
class OwlViTOptions:
    """``[describe.owlvit]``: open-vocabulary detection with local OWL-ViT / OWLv2 weights."""

    required: ClassVar[tuple[str, ...]] = ("weights",)

    #: A local model directory (config.json + weights); nothing is downloaded.
    weights: str = ""
    #: Object and predicate vocabulary; empty = the packaged vocabulary.
    objects: tuple[str, ...] = ()
    predicates: tuple[str, ...] = ()
    threshold: float = 0.1
    batch_size: int = 4
    max_objects: int = 12
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not 0.0 <= self.threshold <= 1.0:
            raise ConfigError(f"threshold must be in [0, 1], got {self.threshold!r}")
        for key in ("batch_size", "max_objects"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{key} must be an integer >= 1, got {value!r}")
        for key in ("objects", "predicates"):
            value = getattr(self, key)
            if not isinstance(value, tuple) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{key} must be a list of strings, got {value!r}")


@dataclass(frozen=True)
class VLMOptions:
    """``[describe.vlm]``: an OpenAI-compatible vision-language model describes each frame."""

    required: ClassVar[tuple[str, ...]] = ("model",)

    base_url: str = "http://127.0.0.1:8000/v1"
    #: The served model name.
    model: str = ""
    #: Name of the environment variable with the API key; empty = no Authorization header.
    api_key_env: str = ""
    #: The instruction sent with each frame; empty = logscan's default.
    instruction: str = ""
    timeout_s: float = 120.0
    max_tokens: int = 400
    concurrency: int = 4

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise ConfigError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        if self.timeout_s <= 0:
            raise ConfigError(f"timeout_s must be > 0, got {self.timeout_s!r}")
        for key in ("max_tokens", "concurrency"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{key} must be an integer >= 1, got {value!r}")


__all__ = ["MATCH_MODES", "AnnotationsOptions", "OwlViTOptions", "VLMOptions"]
