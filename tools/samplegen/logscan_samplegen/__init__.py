"""Sample robot logs: the paper's driving and manipulation scenarios with ground truth.

``generate_samples(outdir)`` writes every log of :data:`SAMPLE_SET` (MCAP,
ROS 1 bag, ROS 2 db3 bag, foxglove MCAP), ``groundtruth.json`` and a contact
sheet; the output depends only on the seeds in :mod:`.scenarios`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from logscan_samplegen.generate import (
        LogResult,
        SampleSet,
        generate_log,
        generate_samples,
        select,
    )
    from logscan_samplegen.perception import NOISE_RATES
    from logscan_samplegen.scenarios import DISTRACTORS, SAMPLE_SET, Distractor, LogSpec

#: Where each public name lives: imported on first use, so that ``logscan --help`` (which
#: registers the ``samples`` command from :mod:`logscan_samplegen.cli`) renders nothing.
_LAZY = {
    "LogResult": "generate",
    "SampleSet": "generate",
    "generate_log": "generate",
    "generate_samples": "generate",
    "select": "generate",
    "NOISE_RATES": "perception",
    "DISTRACTORS": "scenarios",
    "SAMPLE_SET": "scenarios",
    "Distractor": "scenarios",
    "LogSpec": "scenarios",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"logscan_samplegen.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'logscan_samplegen' has no attribute {name!r}")


__all__ = [
    "DISTRACTORS",
    "NOISE_RATES",
    "SAMPLE_SET",
    "Distractor",
    "LogResult",
    "LogSpec",
    "SampleSet",
    "generate_log",
    "generate_samples",
    "select",
]
