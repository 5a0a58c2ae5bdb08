"""Scene describers: sampled frames -> ordered, rendered scene descriptions.

``DESCRIBERS`` (:mod:`logscan.describe.registry`) maps a name to a describer
class; ``describer_from_config(cfg.describe)`` builds the configured one from
its ``[describe.<name>]`` table. Importing this package is light: the names
below are loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from logscan._lazy import lazy_getattr
from logscan.describe.registry import DESCRIBERS, describer_from_config
from logscan.errors import ConfigError

if TYPE_CHECKING:
    from logscan.describe.annotations import AnnotationsDescriber, parse_task_colors
    from logscan.describe.base import DescribeContext, Describer, load_context
    from logscan.describe.owlvit import (
        OwlViTDescriber,
        build_vocabulary,
        detections_to_description,
    )
    from logscan.describe.vlm import VLMDescriber
    from logscan.records import LogInfo

_LAZY = {
    "AnnotationsDescriber": "logscan.describe.annotations",
    "parse_task_colors": "logscan.describe.annotations",
    "DescribeContext": "logscan.describe.base",
    "Describer": "logscan.describe.base",
    "load_context": "logscan.describe.base",
    "OwlViTDescriber": "logscan.describe.owlvit",
    "build_vocabulary": "logscan.describe.owlvit",
    "detections_to_description": "logscan.describe.owlvit",
    "VLMDescriber": "logscan.describe.vlm",
}


__getattr__ = lazy_getattr(__name__, globals(), _LAZY)


def context_for(log: Any, describer: Describer, info: LogInfo | None = None) -> DescribeContext:
    """The describe context of an open log for ``describer`` (its configured topics preloaded)."""
    from logscan.describe.base import load_context

    info = info if info is not None else log.info
    return load_context(log, info, describer.needed_topics(info))


def make_describer(name: str, **options: Any) -> Describer:
    """Build the describer registered as ``name`` from constructor keyword options.

    For code and tests that build a describer by hand; a scan goes through
    :func:`describer_from_config` (the ``[describe.<name>]`` table, validated).
    """
    cls = DESCRIBERS[name]
    try:
        return cls(**options)
    except TypeError as err:
        raise ConfigError(f"describer {name!r}: bad options {sorted(options)}: {err}") from err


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
