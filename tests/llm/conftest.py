"""Fixtures of the LLM tests: the loopback OpenAI-compatible server."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from fakeserver import llm_server

__all__ = ["llm_server"]
