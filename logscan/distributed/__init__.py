"""logscan.distributed: run ``logscan scan`` on a Ray cluster (``--executor ray``).

Ray is an optional extra (``pip install 'logscan[ray]'``): nothing here imports
it at module level, and the local executor never imports this package.
See docs/distributed.md for the design and how to run it on a cluster.
"""

from __future__ import annotations

from logscan.distributed.executor import RayExecutor, RayOptions, run_ray
from logscan.distributed.limiter import ActorLimiter, LeaseLimiter, LimitedBackend
from logscan.distributed.overlay import OverlayCache, SqliteReader, merge_shards
from logscan.distributed.worker import TaskResult, compute_log

__all__ = [
    "ActorLimiter",
    "LeaseLimiter",
    "LimitedBackend",
    "OverlayCache",
    "RayExecutor",
    "RayOptions",
    "SqliteReader",
    "TaskResult",
    "compute_log",
    "merge_shards",
    "run_ray",
]
