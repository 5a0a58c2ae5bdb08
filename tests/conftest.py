"""Repo-wide fixtures: ``llm_server``, a real OpenAI-compatible server on 127.0.0.1."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parent / "llm"))

from fakeserver import llm_server

__all__ = ["llm_server"]
