"""logscan: find semantic anomalies in recorded robot logs.

The method follows Elhafsi et al., "Semantic Anomaly Detection with Large
Language Models" (Autonomous Robots 2023): sample camera frames at 2 Hz,
describe each scene in text, let an LLM judge it with a chain-of-thought
prompt, run classical OOD detectors beside it, and merge flagged frames into
intervals for review in rerun and in an HTML report.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
