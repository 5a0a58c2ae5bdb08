"""The search tests' scanned sample tree, scanned once per worker (see ``search_tree``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from search_tree import make_tree, scan


@pytest.fixture(scope="session")
def scanned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run directory of the scanned sample tree (treat as read-only)."""
    tmp = tmp_path_factory.mktemp("search")
    tree = make_tree(tmp / "logs")
    scan(tree, tmp / "run", tmp / "cache.sqlite")
    return tmp / "run"
