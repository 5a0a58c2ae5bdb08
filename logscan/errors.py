"""Exceptions of logscan: one root, one subclass per layer.

Messages quote the offending value (a path, a topic, a URL) and the cause, so
that the CLI can print ``str(err)`` as the one line a user sees.
"""

from __future__ import annotations


class LogscanError(Exception):
    """Root of every error logscan raises on purpose."""


class ConfigError(LogscanError):
    """A setting or config file is invalid."""


class LogReadError(LogscanError):
    """A log file could not be opened or read."""


class DecodeError(LogscanError):
    """A message (typically an image) could not be decoded."""


class DescribeError(LogscanError):
    """A frame could not be turned into a scene description."""


class LLMError(LogscanError):
    """An LLM backend failed (after its retries)."""


class DetectorError(LogscanError):
    """A detector was misused (unfitted, wrong input) or failed to load."""


class CacheError(LogscanError):
    """The cache store is unusable."""


class OutputError(LogscanError):
    """A recording, report or export could not be written."""


__all__ = [
    "CacheError",
    "ConfigError",
    "DecodeError",
    "DescribeError",
    "DetectorError",
    "LLMError",
    "LogReadError",
    "LogscanError",
    "OutputError",
]
