"""The sampling policy of a scan: one object, built once from the settings.

Apart from :mod:`logscan.logs.sampling` so that holding a policy imports no numpy (a
rescan that reuses every log builds its scan context and opens no log).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from logscan.logs.base import LogReader
    from logscan.logs.sampling import SampleStats
    from logscan.records import EncodedFrame, Frame


@dataclass(frozen=True)
class SamplingPolicy:
    """How a scan samples every camera: the rate and the clock of the grid. The scan, the
    nominal set, accepted intervals and a log's replay all sample through one of these."""

    rate_hz: float = 2.0
    time_source: Literal["log", "header"] = "log"

    @classmethod
    def of(cls, settings: Any) -> SamplingPolicy:
        """The policy of a config or settings object (its ``rate_hz`` and ``time_source``)."""
        return cls(float(settings.rate_hz), settings.time_source)

    def frames(
        self,
        log: LogReader,
        topic: str,
        *,
        stats: SampleStats | None = None,
        window: tuple[int, int] | None = None,
    ) -> Iterator[Frame]:
        """:func:`~logscan.logs.sampling.sample_frames` under this policy."""
        from logscan.logs.sampling import sample_frames

        return sample_frames(log, topic, self.rate_hz, self.time_source, stats, window)

    def encoded(
        self, log: LogReader, topic: str, *, stats: SampleStats | None = None
    ) -> Iterator[EncodedFrame]:
        """:func:`~logscan.logs.sampling.sample_encoded` under this policy."""
        from logscan.logs.sampling import sample_encoded

        return sample_encoded(log, topic, self.rate_hz, self.time_source, stats)


__all__ = ["SamplingPolicy"]
