"""Sample robot logs: the paper's driving and manipulation scenarios with ground truth.

``generate_samples(outdir)`` writes every log of :data:`SAMPLE_SET` (MCAP,
ROS 1 bag, ROS 2 db3 bag, foxglove MCAP), ``groundtruth.json`` and a contact
sheet; the output depends only on the seeds in :mod:`.scenarios`.
"""

from __future__ import annotations

from logscan_samplegen.generate import LogResult, SampleSet, generate_log, generate_samples, select
from logscan_samplegen.perception import NOISE_RATES
from logscan_samplegen.scenarios import DISTRACTORS, SAMPLE_SET, Distractor, LogSpec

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
