"""logscan: find semantic anomalies in recorded robot logs.

The method follows Elhafsi et al., "Semantic Anomaly Detection with Large
Language Models" (Autonomous Robots 2023): sample camera frames at 2 Hz,
describe each scene in text, let an LLM judge it with a chain-of-thought
prompt, run classical OOD detectors beside it, and merge flagged frames into
intervals for review in rerun and in an HTML report.

>>> import logscan
>>> run = logscan.scan("sample_logs/", config={"llm.backend": "none"})  # doctest: +SKIP
>>> run.intervals[["log", "start_ns", "end_ns", "detectors"]]            # doctest: +SKIP
>>> logscan.find(["reports/"], "stop sign on a billboard", top=5)        # doctest: +SKIP
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from logscan.config import ScanConfig, load_config
    from logscan.pipeline import Run, scan
    from logscan.search.hits import find

_LAZY = {
    "scan": ("logscan.pipeline", "scan"),
    "find": ("logscan.search.hits", "find"),
    "Run": ("logscan.pipeline", "Run"),
    "ScanConfig": ("logscan.config", "ScanConfig"),
    "load_config": ("logscan.config", "load_config"),
}


def __getattr__(name: str) -> Any:
    # Lazy so that `import logscan` stays cheap (no torch, no rerun) for CLI start-up.
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'logscan' has no attribute {name!r}")


__all__ = ["Run", "ScanConfig", "__version__", "find", "load_config", "scan"]
