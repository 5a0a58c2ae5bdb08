"""Repo-wide fixtures: ``llm_server``, a real OpenAI-compatible server on 127.0.0.1.

The suite runs on pytest-xdist workers (``-n auto``, one file per worker at a time: see
``addopts`` in pyproject.toml). The workers are the parallelism, so each one runs its
native thread pools (OpenMP/BLAS under torch, numpy, OpenCV) single-threaded: two workers
with a pool per core each would spin against each other on a 2-core machine.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# The CLI tests read rich tables: a fixed terminal width, whatever the shell exports and however
# long the temporary paths in them are (an xdist worker's have a `popen-gwN/` more).
os.environ["COLUMNS"] = "200"

if os.environ.get("PYTEST_XDIST_WORKER"):  # set before torch/numpy start their pools
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parent / "llm"))
sys.path.insert(0, str(Path(__file__).parent / "logs"))  # the log writers (logfiles, ros2bags)

from fakeserver import llm_server

__all__ = ["llm_server"]
