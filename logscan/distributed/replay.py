"""What the Ray driver does with a log besides scanning it: its profile before the fan-out,
and its frames streamed to the sinks again when the tasks could not write the outputs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from logscan.errors import LogscanError
from logscan.models import profile_of
from logscan.pipeline._batching import batched
from logscan.pipeline.cached import cached_map
from logscan.pipeline.context import ScanContext
from logscan.pipeline.log_scan import cameras_of
from logscan.pipeline.stages import DescribeStage

if TYPE_CHECKING:
    from logscan.outputs.sinks import OutputSink


def replay_log(ctx: ScanContext, path: Path, name: str, sinks: Sequence[OutputSink]) -> None:
    """Stream a log's sampled frames and descriptions to ``sinks`` again (no detector, no LLM).

    For an executor that computed the results elsewhere (Ray) and writes the
    per-frame outputs (recordings, thumbnails) here; descriptions come from the cache.
    """
    from logscan.describe import context_for
    from logscan.logs import open_log

    s = ctx.settings
    with open_log(path) as lg:
        context = context_for(lg, ctx.describer, lg.info)
        describe = DescribeStage(ctx.describer, context)
        for cam in cameras_of(ctx, lg.info):
            stream = ctx.sampling.frames(lg, cam.name)
            for batch in batched(stream, s.batch_size):
                descs, _ = cached_map(describe, batch, ctx.cache)
                for frame, desc in zip(batch, descs, strict=True):
                    for sink in sinks:
                        sink.on_frame(name, frame, desc)


def profile_of_log(ctx: ScanContext, path: Path) -> str | None:
    """The profile a log is scanned with; ``None`` for a log that cannot be opened."""
    if ctx.settings.profile != "auto":
        return ctx.settings.profile
    from logscan.logs import open_log

    try:
        with open_log(path) as lg:
            return profile_of(lg.info)
    except LogscanError:
        return None  # the scan reports the broken log


__all__ = ["profile_of_log", "replay_log"]
