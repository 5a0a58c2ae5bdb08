"""Deterministic, filesystem- and entity-safe names for logs and topics.

Reports, thumbnails and recordings all name files and entities after a log path
or a topic; the same input must always give the same name, and two different
inputs must not collide, so every slug ends in a short content hash.
"""

from __future__ import annotations

import hashlib
import re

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


__all__ = ["slug", "topic_entity"]
