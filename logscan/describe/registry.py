"""``DESCRIBERS``: the describer registry, and :func:`describer_from_config`.

Entries are lazy (``"module:Class"``): naming a describer in a config imports
nothing until a scan builds it. A describer class declares what it is
(``expensive``, ``needs_images``, ``fingerprint``; see
:class:`~logscan.describe.base.Describer`), its ``[describe.<name>]`` table
type (``Options``) and ``from_config``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan.registry import Registry

if TYPE_CHECKING:
    from logscan.describe.base import Describer
    from logscan.sections import DescribeConfig

DESCRIBERS: Registry[type[Describer]] = Registry(
    "describer",
    {
        "annotations": "logscan.describe.annotations:AnnotationsDescriber",
        "owlvit": "logscan.describe.owlvit:OwlViTDescriber",
        "relations": "logscan.describe.relations:RelationsDescriber",
        "vlm": "logscan.describe.vlm:VLMDescriber",
    },
    options={
        "annotations": "logscan.describe.options:AnnotationsOptions",
        "owlvit": "logscan.describe.options:OwlViTOptions",
        "relations": "logscan.describe.relations:RelationsOptions",
        "vlm": "logscan.describe.options:VLMOptions",
    },
)


def describer_from_config(describe: DescribeConfig) -> Describer:
    """The describer ``[describe]`` asks for, built by its class from its own table."""
    return DESCRIBERS[describe.describer].from_config(describe)


__all__ = ["DESCRIBERS", "describer_from_config"]
