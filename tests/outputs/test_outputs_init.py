"""The outputs package's public face: a sorted ``__all__`` whose names all resolve."""

from __future__ import annotations

import logscan.outputs as outputs
from logscan.outputs.rerun import RecordingWriter


def test_outputs_all_is_sorted_and_resolves() -> None:
    assert outputs.__all__ == sorted(outputs.__all__)
    for name in outputs.__all__:
        assert callable(getattr(outputs, name)), name
    assert outputs.RecordingWriter is RecordingWriter
