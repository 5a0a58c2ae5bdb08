"""Fixtures of the logs tests; file builders live in logfiles.py."""

from __future__ import annotations

import pytest
from logfiles import ALL_KINDS


@pytest.fixture(params=ALL_KINDS)
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)
