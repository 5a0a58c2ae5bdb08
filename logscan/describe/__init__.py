"""Scene describers: sampled frames -> ordered, rendered scene descriptions.

``DESCRIBERS`` maps a name to a describer class; ``make_describer(name, **config)``
builds one from config keyword options.
"""

from __future__ import annotations

from typing import Any

from logscan.describe.annotations import AnnotationsDescriber, parse_task_colors
from logscan.describe.base import DescribeContext, Describer, load_context
from logscan.describe.owlvit import OwlViTDescriber, build_vocabulary, detections_to_description
from logscan.describe.vlm import VLMDescriber
from logscan.errors import ConfigError
from logscan.records import LogInfo

DESCRIBERS: dict[str, type[Any]] = {
    AnnotationsDescriber.name: AnnotationsDescriber,
    OwlViTDescriber.name: OwlViTDescriber,
    VLMDescriber.name: VLMDescriber,
}


def describer_from_config(describe: Any) -> Describer:
    """The describer a ``DescribeConfig`` (``[describe]`` section) asks for."""
    return make_describer(describe.describer, **describe.describer_options())


def context_for(log: Any, describer: Describer, info: LogInfo | None = None) -> DescribeContext:
    """The describe context of an open log for ``describer`` (its configured topics preloaded)."""
    info = info if info is not None else log.info
    return load_context(log, info, describer.needed_topics(info))


def make_describer(name: str, **config: Any) -> Describer:
    """Build the describer registered as ``name`` with its keyword options."""
    try:
        cls = DESCRIBERS[name]
    except KeyError:
        raise ConfigError(
            f"unknown describer {name!r}; choose one of {sorted(DESCRIBERS)}"
        ) from None
    try:
        return cls(**config)
    except TypeError as err:
        raise ConfigError(f"describer {name!r}: bad options {sorted(config)}: {err}") from err


__all__ = [
    "DESCRIBERS",
    "AnnotationsDescriber",
    "DescribeContext",
    "Describer",
    "OwlViTDescriber",
    "VLMDescriber",
    "build_vocabulary",
    "context_for",
    "describer_from_config",
    "detections_to_description",
    "load_context",
    "make_describer",
    "parse_task_colors",
]
