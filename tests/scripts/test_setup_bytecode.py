"""setup.sh byte-compiles the installed packages, so that a process where
PYTHONDONTWRITEBYTECODE is set (this machine, its CI) does not compile torch again."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest


def test_the_heavy_packages_a_scan_imports_have_their_bytecode() -> None:
    stamps = list(Path(sys.prefix).glob(".logscan-bytecode-*"))
    if not stamps:
        pytest.skip(f"{sys.prefix} was not set up by scripts/setup.sh")
    for name in ("torch", "transformers", "pandas", "rerun", "sentence_transformers"):
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.cached is not None, name
        assert Path(spec.cached).is_file(), f"{name}: no bytecode at {spec.cached}"
