"""The plugged config sections, ``[describe]``, ``[llm]`` and ``[detect]``: what a plugin's
``from_config`` gets.

A describer, an LLM backend or a detector builds itself from its section
(``cls.from_config(section)``, reading ``section.plugin_options(cls.name)``), so
the sections live here, at the bottom layer, where every stage may import them;
:mod:`logscan.config` (which reads TOML, validates and re-exports these) stays
above the stages.

Each section finds the options type of a plugin in its stage's registry
(``DESCRIBERS``, ``BACKENDS``, ``DETECTORS``). The registry is named, not imported,
and loaded on first use the way a registry loads its own lazy entries
(``"module:attr"``): the bottom layer imports no stage.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from logscan.config_compat import FlatLLMReaders
from logscan.registry import Registry, parse_options

Profile = Literal["driving", "manipulation"]
#: The scan profiles (``[scan] profile`` also takes ``auto``: per log, by what it carries).
PROFILES: tuple[Profile, ...] = ("driving", "manipulation")
#: ``[llm] backend`` value that runs no LLM (the default; ``logscan.llm.registry`` re-exports it).
NO_BACKEND = "none"
#: The values of ``[detect] calibration_groups``.
CALIBRATION_GROUPS = ("log", "camera", "none")


def _registry(path: str) -> Registry[Any]:
    module, _, attr = path.partition(":")
    found: Registry[Any] = getattr(importlib.import_module(module), attr)
    return found


def _plugin_options(section: str, registry: str, plugins: Mapping[str, Any], name: str) -> Any:
    """The validated ``[section.name]`` table, or that plugin's default options if unset."""
    if name in plugins:
        return plugins[name]
    return parse_options(_registry(registry).options_type(name), {}, f"[{section}.{name}]")


@dataclass(frozen=True)
class DescribeConfig:
    """``[describe]``: which describer, and one option table per describer.

    ``[describe.annotations]``, ``[describe.owlvit]``, ``[describe.vlm]`` (any
    registered describer's name) hold that describer's options, validated by its
    ``Options`` type when the config is loaded and passed only to it.
    """

    #: Where the describer registry lives (``"module:attr"``, loaded on first use).
    REGISTRY: ClassVar[str] = "logscan.describe.registry:DESCRIBERS"

    describer: str = "relations"
    #: Per describer, its validated ``[describe.<name>]`` table (an ``Options`` instance).
    plugins: Mapping[str, Any] = field(default_factory=dict)

    def plugin_options(self, name: str | None = None) -> Any:
        """The options of describer ``name`` (default: the configured one); defaults if unset."""
        return _plugin_options("describe", self.REGISTRY, self.plugins, name or self.describer)


@dataclass(frozen=True)
class LLMConfig(FlatLLMReaders):
    """``[llm]``: which backend and how the monitor asks it; one option table per backend.

    ``[llm.openai]``, ``[llm.local]``, ``[llm.llamacpp]`` (any registered
    backend's name) hold that backend's options, validated by its ``Options``
    type when the config is loaded and passed only to it.
    """

    #: Where the backend registry lives (``"module:attr"``, loaded on first use).
    REGISTRY: ClassVar[str] = "logscan.llm.registry:BACKENDS"

    #: "none" (the default: the fast detectors alone), "local" (the embedded SmolLM2-135M
    #: through transformers), "llamacpp" (a GGUF through llama-cpp-python, an extra) or
    #: "openai" (any OpenAI-compatible server). On the sample logs the embedded model adds
    #: nothing to the fused result (README, "About the embedded LLM"), so it is opt-in.
    backend: str = NO_BACKEND
    #: Requests in flight at once (a server backend also sizes its connection pool by it).
    concurrency: int = 8
    temperature: float = 0.0
    ensemble: int = 0
    #: Ask the LLM only where a fast detector flags or the description is novel.
    #: ``None`` (the default) means: on for an embedded backend (``local``, ``llamacpp``),
    #: whose time per description would dominate a scan, off for a server.
    cascade: bool | None = None
    #: A frame counts as novel for the cascade when a text detector's score exceeds
    #: ``cascade_margin`` x its threshold.
    cascade_margin: float = 0.8
    #: Finish the scan with the other detectors when the breaker opens (else stop, exit 1).
    keep_going: bool = False
    #: How long learned server capabilities are remembered in the cache (seconds).
    capabilities_ttl_s: float = 900.0
    #: What the LLM may spend: a request count (``200``) or a time (``"20m"``); the most
    #: uncertain frames are asked first, the rest keep no verdict. Empty: no limit.
    budget: str | int = ""
    #: The longest answer asked for (tokens).
    max_tokens: int = 1024
    #: Per backend, its validated ``[llm.<name>]`` table (an ``Options`` instance).
    plugins: Mapping[str, Any] = field(default_factory=dict)

    def plugin_options(self, name: str | None = None) -> Any:
        """The options of backend ``name`` (default: the configured one); defaults if unset."""
        return _plugin_options("llm", self.REGISTRY, self.plugins, name or self.backend)


@dataclass(frozen=True)
class DetectConfig:
    """``[detect]``: how detectors are calibrated, and one option table per detector.

    ``[detect.mahalanobis]``, ``[detect.embedding]`` (any registered detector's
    name) hold that detector's keyword options, kept as written (``detectors``) and
    read through the detector's ``Options`` type (:meth:`plugin_options`).
    """

    #: Where the detector registry lives (``"module:attr"``, loaded on first use).
    REGISTRY: ClassVar[str] = "logscan.detectors.registry:DETECTORS"

    #: A detector's threshold is this quantile of its scores on held-out nominal data,
    #: so about ``1 - quantile`` of unseen nominal frames are flagged.
    quantile: float = 0.95
    #: Share of the nominal data (whole logs where there are several) held out to calibrate.
    calibration_fraction: float = 0.25
    #: What is held out whole for calibration, so the threshold is measured on data the
    #: detector has not seen: ``log`` (each nominal log), ``camera`` (each camera of each
    #: log: a fleet whose cameras differ more than its drives) or ``none`` (contiguous
    #: blocks of frames, for a nominal set of one long log).
    calibration_groups: str = "log"
    #: ``[detect.<name>]`` tables as written: keyword options of that detector (e.g.
    #: ``[detect.mahalanobis] n_components = 16``); they may set ``quantile`` too.
    detectors: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def plugin_options(self, name: str, **defaults: Any) -> Any:
        """Detector ``name``'s options: its table over ``defaults`` (e.g. the scan's seed)
        and this section's quantile and calibration share; DetectorError for a bad key."""
        cls = _registry(self.REGISTRY)[name]
        base = {
            "quantile": self.quantile,
            "calibration_fraction": self.calibration_fraction,
            **defaults,
        }
        return cls.options(self.detectors.get(name, {}), **base)


#: Executor name -> class (``module:class`` entries, imported on first use). Declared here,
#: at the bottom, so that the config checks ``scan.executor`` against the registry without
#: importing an executor; ``logscan.pipeline.executors`` re-exports it.
EXECUTORS: Registry[Any] = Registry(
    "executor",
    {
        "local": "logscan.pipeline.executors:LocalExecutor",
        "ray": "logscan.distributed.executor:RayExecutor",
    },
    options={
        "local": "logscan.pipeline.executors:LocalOptions",
        "ray": "logscan.distributed.cluster:RayOptions",
    },
)

__all__ = [
    "CALIBRATION_GROUPS",
    "EXECUTORS",
    "NO_BACKEND",
    "PROFILES",
    "DescribeConfig",
    "DetectConfig",
    "LLMConfig",
    "Profile",
]
