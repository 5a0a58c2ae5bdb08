"""``ScanContext``: everything one scan needs, built once from the :class:`ScanConfig`.

:meth:`ScanContext.from_config` is the only reader of ``ScanConfig`` in the
scan: it turns the config into typed settings (:class:`ScanSettings`,
:class:`~logscan.config.FusionConfig`, :class:`~logscan.pipeline.policies.Cascade`)
and builds the stage objects — describer, LLM backend (wrapped in a shared
rate limiter where one is given) and monitors, detector bundles — lazily, so a
scan of zero logs loads no model. ``scan_log`` and the executors read the
context, never the config.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from logscan.cache import Cache
from logscan.config import FusionConfig, ScanConfig
from logscan.errors import ConfigError
from logscan.logs.policy import SamplingPolicy
from logscan.models import ModelStore
from logscan.pipeline.policies import Cascade
from logscan.pipeline.run import NullProgress, Progress
from logscan.pipeline.stages import describe_fingerprint

if TYPE_CHECKING:
    from logscan.describe.base import Describer
    from logscan.detectors import DetectorBundle
    from logscan.llm import LLMBackend, Monitor
    from logscan.llm.budget import Budget
    from logscan.llm.limited import Limiter


@dataclass(frozen=True)
class ScanSettings:
    """The plain settings ``scan_log`` reads (from ``[scan]``, ``[intervals]``, ``[llm]``)."""

    rate_hz: float
    time_source: Literal["log", "header"]
    batch_size: int
    #: Only these camera topics (empty: every camera).
    cameras: tuple[str, ...]
    #: ``auto`` (per log, from its topics) or a fixed profile.
    profile: str
    strict: bool
    min_coverage: float
    max_gap_frames: int
    min_frames: int
    #: Per profile: the detectors scored, and those fused into the flag (``llm`` among them).
    detectors: Mapping[str, tuple[str, ...]]
    fused: Mapping[str, tuple[str, ...]]
    llm_backend: str
    #: ``none``, ``embedded`` or ``remote`` (from the backend's declared capabilities).
    llm_kind: str
    llm_concurrency: int
    #: ``llm.budget``: requests or time the LLM may spend, most uncertain frames first.
    llm_budget: Budget | None
    #: Finish without the LLM when its endpoint fails for good (else the scan stops).
    keep_going: bool
    #: Which outputs the scan writes besides the tables.
    thumbnails: bool
    recordings: bool
    report: bool
    index: bool
    #: ``EXECUTORS`` entry, and the Ray cluster for ``ray``.
    executor: str
    ray_address: str


def _settings(cfg: ScanConfig) -> ScanSettings:
    return ScanSettings(
        rate_hz=cfg.rate_hz,
        time_source=cfg.time_source,
        batch_size=cfg.batch_size,
        cameras=tuple(cfg.cameras),
        profile=cfg.profile,
        strict=cfg.strict,
        min_coverage=cfg.min_coverage,
        max_gap_frames=cfg.intervals.max_gap_frames,
        min_frames=cfg.intervals.min_frames,
        detectors={p: tuple(cfg.detectors_for(p)) for p in cfg.profiles},
        fused={p: tuple(cfg.fused_for(p)) for p in cfg.profiles},
        llm_backend=cfg.llm.backend,
        llm_kind=llm_kind(cfg),
        llm_concurrency=cfg.llm.concurrency,
        llm_budget=_budget(cfg),
        keep_going=cfg.llm.keep_going,
        thumbnails=cfg.thumbnails,
        recordings=cfg.recordings,
        report=cfg.report,
        index=cfg.index,
        executor=cfg.executor,
        ray_address=cfg.ray_address,
    )


def _budget(cfg: ScanConfig) -> Budget | None:
    from logscan.llm.budget import Budget

    return Budget.parse(cfg.llm.budget)


def _make_describer(cfg: ScanConfig) -> Describer:
    """The describer of ``[describe]`` (the integrator swaps in the registry's factory here)."""
    from logscan.describe import describer_from_config

    describer: Describer = describer_from_config(cfg.describe)
    return describer


def _make_backend(cfg: ScanConfig) -> LLMBackend:
    """The LLM backend of ``[llm]``, built by its registry entry from its own table."""
    from logscan.llm import backend_from_config

    backend = backend_from_config(cfg.llm)
    if backend is None:  # callers ask only when the scan judges (``ScanContext.judges``)
        raise ConfigError("llm.backend is 'none': this scan has no LLM backend to build")
    return backend


def llm_kind(cfg: ScanConfig) -> str:
    """``none``, ``embedded`` (runs inside each worker) or ``remote`` (a shared endpoint)."""
    from logscan.llm.registry import backend_class

    judge = backend_class(cfg.llm)
    if judge is None:
        return "none"
    return "remote" if judge.remote else "embedded"


def shared_endpoint(cfg: ScanConfig) -> bool:
    """Whether every worker of a scan talks to one LLM endpoint that needs one global limit.

    An embedded model runs inside each worker; a server is shared by all of them. The
    backend's declared ``remote`` capability decides, not its name.
    """
    return llm_kind(cfg) == "remote"


@dataclass
class ScanContext:
    """The settings and stage objects of one scan (one per process: a Ray worker builds its own)."""

    config: ScanConfig
    settings: ScanSettings
    fusion: FusionConfig
    #: How every camera is sampled (rate and clock), built once from the settings.
    sampling: SamplingPolicy
    cascade: Cascade | None
    cache: Cache
    models: ModelStore
    progress: Progress = field(default_factory=NullProgress)
    limiter: Limiter | None = None
    #: With ``llm.budget``: the verdicts asked ahead of the logs (``pipeline/llm_plan.py``).
    llm_plan: Any = None
    _describer: Describer | None = None
    _backend: LLMBackend | None = None
    _monitors: dict[str, Monitor] = field(default_factory=dict)

    @classmethod
    def from_config(
        cls,
        cfg: ScanConfig,
        *,
        cache: Cache | None = None,
        progress: Progress | None = None,
        limiter: Limiter | None = None,
        bundles: Mapping[str, DetectorBundle | None] | None = None,
    ) -> ScanContext:
        """Build the context; ``bundles`` are fitted detector bundles by profile (Ray workers)."""
        cache = cache if cache is not None else Cache(Path(cfg.cache))
        cascade = Cascade(margin=cfg.llm.cascade_margin) if cfg.cascade else None
        return cls(
            config=cfg,
            settings=_settings(cfg),
            fusion=cfg.fusion,
            sampling=SamplingPolicy.of(cfg),
            cascade=cascade,
            cache=cache,
            models=ModelStore(cfg, cache, preloaded=bundles),
            progress=progress if progress is not None else NullProgress(),
            limiter=limiter if shared_endpoint(cfg) else None,
        )

    def with_progress(self, progress: Progress) -> ScanContext:
        return dataclasses.replace(self, progress=progress)

    # -- stage objects, built on first use ------------------------------------------------
    @property
    def describer(self) -> Describer:
        if self._describer is None:
            self._describer = _make_describer(self.config)
        return self._describer

    def backend(self) -> LLMBackend:
        if self._backend is None:
            backend = _make_backend(self.config)
            if self.limiter is not None:
                from logscan.llm.limited import LimitedBackend

                backend = LimitedBackend(backend, self.limiter)  # type: ignore[assignment]
            self._backend = backend
        return self._backend

    @property
    def judges(self) -> bool:
        """Whether an LLM judges this scan (``llm.backend`` other than ``none``)."""
        return self.settings.llm_kind != "none"

    def monitor(self, profile: str) -> Monitor | None:
        """The LLM monitor of ``profile`` (one per profile, sharing one backend)."""
        if not self.judges:
            return None
        if profile not in self._monitors:
            from logscan.llm import Monitor

            llm = self.config.llm
            self._monitors[profile] = Monitor(
                self.backend(),
                profile=profile,
                cache=self.cache,
                ensemble=llm.ensemble,
                temperature=llm.temperature,
                concurrency=llm.concurrency,
                capabilities_ttl_s=llm.capabilities_ttl_s,
                max_tokens=llm.max_tokens,
            )
        return self._monitors[profile]

    def monitors(self) -> Mapping[str, Monitor]:
        return dict(self._monitors)

    def bundle(self, profile: str) -> DetectorBundle | None:
        return self.models.bundle(profile)


__all__ = [
    "ScanContext",
    "ScanSettings",
    "describe_fingerprint",
    "shared_endpoint",
]
