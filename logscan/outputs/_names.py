"""Deterministic, filesystem- and entity-safe names for logs and topics.

Reports, thumbnails and recordings all name files and entities after a log path
or a topic; the same input must always give the same name, and two different
inputs must not collide, so every slug ends in a short content hash.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable

_UNSAFE = re.compile(r"[^A-Za-z0-9]+")


def slug(*parts: str, max_len: int = 48) -> str:
    """A readable ASCII slug of ``parts`` plus an 8-hex hash of their exact text."""
    text = "_".join(_UNSAFE.sub("_", p).strip("_") for p in parts if p)
    text = text[-max_len:].strip("_") or "x"
    digest = hashlib.sha1("\0".join(parts).encode("utf-8")).hexdigest()[:8]
    return f"{text}-{digest}"


def topic_entity(topic: str) -> str:
    """A one-level rerun entity name for a topic: ``/camera/front/image`` -> ``camera_front_image``."""
    name = _UNSAFE.sub("_", topic).strip("_")
    return name or "topic"


#: The report's script, beside ``index.html``.
REPORT_SCRIPT = "report.js"


def log_page_relpath(log: str) -> str:
    """The per-log page of ``log``, relative to the run directory."""
    return f"logs/{slug(log)}.html"


def report_pages(logs: Iterable[str]) -> list[str]:
    """Every file of a run's report for ``logs``, relative to the run directory."""
    return ["index.html", REPORT_SCRIPT, *(log_page_relpath(log) for log in logs)]


__all__ = ["REPORT_SCRIPT", "log_page_relpath", "report_pages", "slug", "topic_entity"]
