"""Fleet search: every sampled frame of a run in a vector index, and ``find`` over many runs.

The scan writes ``RUN/index/`` (:class:`~logscan.search.sink.IndexSink`); :func:`find`
searches one run, several, or a folder of runs in one call, by text or "more like this"
(a run's interval or a log's moment), and returns the ranked hits merged into
intervals as a DataFrame. See docs/search.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from logscan._lazy import lazy_getattr

if TYPE_CHECKING:
    from logscan.search.hits import find, search
    from logscan.search.query import resolve_runs
    from logscan.search.result import write_result
    from logscan.search.schema import SearchError
    from logscan.search.sink import IndexSink

__all__ = ["IndexSink", "SearchError", "find", "resolve_runs", "search", "write_result"]

__getattr__: Any = lazy_getattr(
    __name__,
    globals(),
    {
        "IndexSink": "logscan.search.sink",
        "SearchError": "logscan.search.schema",
        "find": "logscan.search.hits",
        "search": "logscan.search.hits",
        "resolve_runs": "logscan.search.query",
        "write_result": "logscan.search.result",
    },
)
