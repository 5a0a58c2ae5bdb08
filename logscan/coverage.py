"""What a scan could see: description states per camera, coverage warnings, notes.

Pure bookkeeping over the pipeline's per-frame rows: how many sampled frames of
each camera were ``described``, ``empty`` (observed), ``unmatched`` or
``no_source`` (unobserved), how many camera frames could not be decoded, and
the one-line warnings and notes a user must read. The pipeline puts the counts
into ``run.json`` (per log, per camera) and the summary; ``--strict`` turns a
coverage warning into a failed log (:class:`CoverageError`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from logscan.errors import LogscanError
from logscan.records import OBSERVED_STATES, PerceptionLink, SceneDescription

#: A camera whose observed share of sampled frames is below this gets a warning.
MIN_COVERAGE = 0.9
STATES = ("described", "empty", "unmatched", "no_source")


class CoverageError(LogscanError):
    """``--strict``: a camera of the log was described for too few of its frames."""


@dataclass
class CameraCoverage:
    """Description states of one camera's sampled frames, and how it was described."""

    camera: str
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STATES, 0))
    topics: dict[str, int] = field(default_factory=dict)
    corrupt: int = 0
    link: PerceptionLink | None = None

    @property
    def frames(self) -> int:
        return sum(self.counts.values())

    @property
    def observed(self) -> int:
        return sum(n for s, n in self.counts.items() if s in OBSERVED_STATES)

    @property
    def coverage(self) -> float | None:
        """Observed share of the sampled frames (``None`` for a camera with none)."""
        return self.observed / self.frames if self.frames else None

    @property
    def topic(self) -> str | None:
        """The perception topic that describes this camera, where there is one."""
        if self.link is not None and self.link.topic:
            return self.link.topic
        return max(self.topics, key=lambda t: self.topics[t]) if self.topics else None

    @property
    def has_perception(self) -> bool:
        """Whether the log holds perception for this camera (else it is judged from images)."""
        if self.link is not None:
            return self.link.association != "none"
        return self.counts["no_source"] < self.frames

    def add(self, desc: SceneDescription) -> None:
        state = desc.state if desc.state in self.counts else "unmatched"
        self.counts[state] += 1
        if desc.topic:
            self.topics[desc.topic] = self.topics.get(desc.topic, 0) + 1

    def to_json(self) -> dict[str, Any]:
        link = self.link
        cov = self.coverage
        return {
            "frames": self.frames,
            **self.counts,
            "observed": self.observed,
            "coverage": None if cov is None else round(cov, 4),
            "corrupt_frames": self.corrupt,
            "perception_topic": self.topic,
            "association": None if link is None else link.association,
            "match_by": None if link is None else link.match_by,
            "lag_ms": None if link is None or link.lag_ns is None else round(link.lag_ns / 1e6, 1),
            "tolerance_ms": None if link is None else round(link.tolerance_ns / 1e6, 1),
        }


def count_coverage(
    cameras: Iterable[str],
    descriptions: Iterable[tuple[str, SceneDescription]],
    links: Mapping[str, PerceptionLink] | None = None,
    corrupt: Mapping[str, int] | None = None,
) -> dict[str, CameraCoverage]:
    """Per camera, the states of its ``(camera, description)`` rows."""
    links = links or {}
    corrupt = corrupt or {}
    out = {c: CameraCoverage(c, link=links.get(c), corrupt=int(corrupt.get(c, 0))) for c in cameras}
    for camera, desc in descriptions:
        out.setdefault(camera, CameraCoverage(camera, link=links.get(camera))).add(desc)
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def coverage_warnings(
    log: str, coverages: Mapping[str, CameraCoverage], min_coverage: float = MIN_COVERAGE
) -> list[str]:
    """One line per camera that has perception but is observed on < ``min_coverage`` of its frames.

    A camera without any perception (``no_source``) is judged from images: that is a
    note (:func:`images_only_note`), not a coverage warning.
    """
    out = []
    for cam, cov in coverages.items():
        share = cov.coverage
        if share is None or share >= min_coverage or not cov.has_perception:
            continue
        link = cov.link
        topic = cov.topic or "?"
        lag = "lag unmeasured"
        if link is not None and link.lag_ns is not None:
            lag = f"measured lag {link.lag_ns / 1e6:.0f} ms"
        how = ""
        tol_ms = 0.0
        if link is not None:
            tol_ms = link.tolerance_ns / 1e6
            how = f", matched by {link.match_by.replace('_', ' ')} within {tol_ms:.0f} ms"
        fix = (
            f"set [describe] tolerance_ms (now {tol_ms:.0f} ms) above the lag, or [describe] topic "
            f"to the perception topic of {cam}"
        )
        out.append(
            f"{log}: camera {cam}: perception {topic} covers {_pct(share)} of sampled frames "
            f"({cov.observed}/{cov.frames}; {lag}{how}); the other "
            f"{cov.frames - cov.observed} frames are unobserved: {fix}"
        )
    return out


#: Describers that see pixels, named to a user whose log has no perception.
PIXEL_DESCRIBERS = (
    "describe.describer = 'owlvit' (OWL-ViT weights in [describe.owlvit] weights)",
    "describe.describer = 'vlm' (a VLM endpoint in [describe.vlm] base_url and model)",
)


def images_only_note(
    log: str, coverages: Mapping[str, CameraCoverage], image_detectors: Sequence[str]
) -> str | None:
    """The one note for a log with camera(s) that have no perception, or ``None``."""
    cams = [c for c, cov in coverages.items() if cov.frames and not cov.has_perception]
    if not cams:
        return None
    every = len(cams) == len([c for c in coverages.values() if c.frames])
    where = "no perception topic" if every else f"no perception for {', '.join(cams)}"
    by = ", ".join(image_detectors) if image_detectors else "no image detector: none is fitted"
    return (
        f"{log}: {where}: judged from images only (by {by}; text detectors and the LLM "
        f"see nothing there); to describe it, set {' or '.join(PIXEL_DESCRIBERS)}"
    )


def corrupt_warning(log: str, camera: str, corrupt: Sequence[tuple[int, str]]) -> str | None:
    """One line for a camera with undecodable frames (the first error quoted)."""
    if not corrupt:
        return None
    first = corrupt[0][1]
    return (
        f"{log}: camera {camera}: {len(corrupt)} sampled frame(s) could not be decoded and were "
        f"skipped (first: {first})"
    )


__all__ = [
    "MIN_COVERAGE",
    "PIXEL_DESCRIBERS",
    "STATES",
    "CameraCoverage",
    "CoverageError",
    "corrupt_warning",
    "count_coverage",
    "coverage_warnings",
    "images_only_note",
]
