"""Scan configuration: ``logscan.toml`` plus command-line overrides.

Every CLI option of ``logscan scan`` has a key here, so a team can check a
config into its repository and run the same scan everywhere. Profiles
(``driving``, ``manipulation``) pick the prompt template and the detectors;
``auto`` picks per log by what it carries (a ``/task`` topic means
manipulation).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Literal

from logscan.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Profile = Literal["driving", "manipulation"]
PROFILES: tuple[Profile, ...] = ("driving", "manipulation")


@dataclass(frozen=True)
class DescribeConfig:
    describer: str = "annotations"
    #: Perception topic to describe from; empty = per camera its own (exact, non-"noisy")
    #: perception; ``/perception/{camera}/scene`` names one per camera.
    topic: str = ""
    #: Largest offset of a perception match; 0 = derived per camera from the log
    #: (camera and perception periods, measured lag).
    tolerance_ms: float = 0.0
    #: Match frames to perception on message stamps, on log time (causally), or ``auto``
    #: (stamps when most messages carry one).
    match: str = "auto"
    #: Label map for numeric class ids: one name per line (line k = id k) or ``id name`` pairs.
    labels: str = ""
    #: ``[describe.json]``: dotted paths of JSON perception fields (``label = "obj.type"``;
    #: keys label, predicate, score, box, track_id, objects, stamp, camera) and ``box_format``.
    json: Mapping[str, Any] = field(default_factory=dict)
    #: Extra keyword options for the describer (e.g. owlvit weights path, vlm endpoint).
    options: Mapping[str, Any] = field(default_factory=dict)

    def describer_options(self) -> dict[str, Any]:
        """Keyword options for ``make_describer(self.describer, **...)``."""
        opts: dict[str, Any] = {"topic": self.topic, "tolerance_ms": self.tolerance_ms}
        if self.match != "auto":
            opts["match"] = self.match
        if self.labels:
            opts["labels"] = self.labels
        if self.json:
            opts["json_map"] = dict(self.json)
        opts.update(self.options)
        return opts


@dataclass(frozen=True)
class LLMConfig:
    #: "none" (the default: the fast detectors alone), "local" (the embedded SmolLM2-135M
    #: through transformers), "llamacpp" (a GGUF through llama-cpp-python, an extra) or
    #: "openai" (any OpenAI-compatible server). On the sample logs the embedded model adds
    #: nothing to the fused result (README, "About the embedded LLM"), so it is opt-in.
    backend: str = "none"
    base_url: str = ""
    model: str = ""
    #: Name of the environment variable that holds the API key (never the key itself).
    #: Optional: when the variable is unset no ``Authorization`` header is sent
    #: (local servers need none; a hosted API answers 401, which stops the scan).
    api_key_env: str = "OPENAI_API_KEY"
    model_path: str = ""
    concurrency: int = 8
    timeout_s: float = 60.0
    max_retries: int = 4
    temperature: float = 0.0
    ensemble: int = 0
    #: Ask the LLM only where a fast detector flags or the description is novel.
    #: ``None`` (the default) means: on for an embedded model (``local``, ``llamacpp``),
    #: whose ~0.1-0.3 s per description would dominate a scan, off for a server.
    cascade: bool | None = None
    #: A frame counts as novel for the cascade when a text detector's score exceeds
    #: ``cascade_margin`` x its threshold.
    cascade_margin: float = 0.8
    #: Structured output: "auto" (learn what the server accepts: json_schema, then
    #: json_object with the schema in the prompt, then the paper's free text) or one
    #: of those three, forced.
    structured: str = "auto"
    #: Token logprobs for the score: None = use them where the server returns them.
    logprobs: bool | None = None
    #: Stop asking an endpoint after this many consecutive failures of one kind.
    breaker_threshold: int = 3
    #: Finish the scan with the other detectors when the breaker opens (else stop, exit 1).
    keep_going: bool = False
    #: How long learned server capabilities are remembered in the cache (seconds).
    capabilities_ttl_s: float = 900.0


@dataclass(frozen=True)
class FusionConfig:
    mode: Literal["any", "k_of_n", "weighted"] = "any"
    k: int = 2
    weights: Mapping[str, float] = field(default_factory=dict)
    weighted_threshold: float = 0.5
    #: Detectors whose flags are fused; empty = the profile's default.
    detectors: tuple[str, ...] = ()


@dataclass(frozen=True)
class DetectConfig:
    """``[detect]``: how detectors are calibrated, and one option table per detector."""

    #: A detector's threshold is this quantile of its scores on held-out nominal data,
    #: so about ``1 - quantile`` of unseen nominal frames are flagged.
    quantile: float = 0.95
    #: Share of the nominal data (whole logs where there are several) held out to calibrate.
    calibration_fraction: float = 0.25
    #: ``[detect.<name>]`` tables: keyword options of that detector (e.g.
    #: ``[detect.mahalanobis] n_components = 16``); they may set ``quantile`` too.
    detectors: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class IntervalConfig:
    max_gap_frames: int = 1
    min_frames: int = 1


@dataclass(frozen=True)
class ProfileConfig:
    detectors: tuple[str, ...]
    fused: tuple[str, ...]


DEFAULT_PROFILES: Mapping[str, ProfileConfig] = {
    # Driving: the paper's image baselines beside the text detectors.
    "driving": ProfileConfig(
        detectors=("embedding", "mahalanobis", "scod"), fused=("embedding", "llm")
    ),
    # Manipulation: the paper's autoencoder baseline beside the text detectors.
    "manipulation": ProfileConfig(
        detectors=("embedding", "autoencoder"), fused=("embedding", "llm")
    ),
}


@dataclass(frozen=True)
class ScanConfig:
    rate_hz: float = 2.0
    profile: Literal["driving", "manipulation", "auto"] = "auto"
    time_source: Literal["log", "header"] = "log"
    #: Camera topics to scan; empty = every camera topic.
    cameras: tuple[str, ...] = ()
    #: Detectors to run; empty = the profile's default.
    detectors: tuple[str, ...] = ()
    nominal: str = ""
    models: str = ""
    cache: str = ".logscan-cache/cache.sqlite"
    batch_size: int = 32
    seed: int = 0
    thumbnails: bool = True
    recordings: bool = True
    report: bool = True
    #: Where per-log compute runs: "local" (this process) or "ray" (a Ray cluster).
    executor: Literal["local", "ray"] = "local"
    #: Ray cluster for ``executor = "ray"``: "" starts a local one, "auto", or "ray://host:10001".
    ray_address: str = ""
    #: A camera with perception observed on fewer than this share of its sampled
    #: frames gets a coverage warning; with ``strict`` the log fails instead.
    min_coverage: float = 0.9
    strict: bool = False
    describe: DescribeConfig = field(default_factory=DescribeConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    intervals: IntervalConfig = field(default_factory=IntervalConfig)
    profiles: Mapping[str, ProfileConfig] = field(default_factory=lambda: dict(DEFAULT_PROFILES))

    def detectors_for(self, profile: str) -> tuple[str, ...]:
        if self.detectors:
            return tuple(d for d in self.detectors if d != "llm")
        return self.profiles[profile].detectors

    def fused_for(self, profile: str) -> tuple[str, ...]:
        return self.fusion.detectors or self.profiles[profile].fused

    @property
    def cascade(self) -> bool:
        """Whether the LLM stage runs as a cascade behind the fast detectors."""
        if self.llm.cascade is None:
            return self.llm.backend in ("local", "llamacpp")
        return self.llm.cascade

    def to_dict(self) -> dict[str, Any]:
        return _plain(self)


def _plain(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


_SECTIONS = {
    "describe": DescribeConfig,
    "llm": LLMConfig,
    "fusion": FusionConfig,
    "intervals": IntervalConfig,
}


def _build(cls: type, data: Mapping[str, Any], where: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(
                f"{where}: unknown setting {key!r} (known: {', '.join(sorted(known))})"
            )
        if isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ConfigError(f"{where}: {err}") from err


def config_from_mapping(data: Mapping[str, Any], where: str = "config") -> ScanConfig:
    """Build a :class:`ScanConfig` from a parsed TOML mapping (``[scan]`` + sections)."""
    data = dict(data)
    top: dict[str, Any] = dict(data.pop("scan", {}))
    if "detect" in data:
        top["detect"] = detect_from_mapping(data.pop("detect"), f"{where} [detect]")
    for name, cls in _SECTIONS.items():
        if name in data:
            top[name] = _build(cls, data.pop(name), f"{where} [{name}]")
    if "profiles" in data:
        profiles = dict(DEFAULT_PROFILES)
        for pname, pdata in data.pop("profiles").items():
            base = profiles.get(
                pname, ProfileConfig(detectors=("embedding",), fused=("embedding",))
            )
            profiles[pname] = replace(base, **{k: tuple(v) for k, v in pdata.items()})
        top["profiles"] = profiles
    if data:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(sorted(data))}")
    cfg = _build(ScanConfig, top, f"{where} [scan]")
    validate(cfg, where)
    return cfg


def load_config(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> ScanConfig:
    """Read ``path`` (TOML) if given, then apply dotted ``overrides`` (``"llm.backend": "openai"``)."""
    data: dict[str, Any] = {}
    where = "defaults"
    if path is not None:
        where = repr(str(path))
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"{where}: config file not found") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{where}: invalid TOML: {err}") from err
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        section, _, key = dotted.rpartition(".")
        target = data.setdefault(section or "scan", {})
        target[key] = value
    return config_from_mapping(data, where)


def validate(cfg: ScanConfig, where: str = "config") -> None:
    if cfg.rate_hz <= 0:
        raise ConfigError(f"{where}: rate_hz must be > 0, got {cfg.rate_hz!r}")
    if cfg.profile not in (*PROFILES, "auto"):
        raise ConfigError(
            f"{where}: profile must be driving, manipulation or auto, got {cfg.profile!r}"
        )
    if cfg.time_source not in ("log", "header"):
        raise ConfigError(
            f"{where}: time_source must be 'log' or 'header', got {cfg.time_source!r}"
        )
    if cfg.llm.backend not in ("local", "llamacpp", "openai", "none"):
        raise ConfigError(
            f"{where}: llm.backend must be none, local, llamacpp or openai, got {cfg.llm.backend!r}"
        )
    if cfg.llm.backend == "openai" and not cfg.llm.base_url:
        raise ConfigError(f"{where}: llm.backend = 'openai' needs llm.base_url")
    if cfg.llm.structured not in ("auto", "json_schema", "json_object", "text"):
        raise ConfigError(
            f"{where}: llm.structured must be auto, json_schema, json_object or text, "
            f"got {cfg.llm.structured!r}"
        )
    if cfg.llm.logprobs not in (None, True, False):
        raise ConfigError(f"{where}: llm.logprobs must be true or false, got {cfg.llm.logprobs!r}")
    if not isinstance(cfg.llm.breaker_threshold, int) or cfg.llm.breaker_threshold < 1:
        raise ConfigError(
            f"{where}: llm.breaker_threshold must be an integer >= 1, got {cfg.llm.breaker_threshold!r}"
        )
    if cfg.llm.capabilities_ttl_s < 0:
        raise ConfigError(
            f"{where}: llm.capabilities_ttl_s must be >= 0, got {cfg.llm.capabilities_ttl_s!r}"
        )
    if cfg.fusion.mode not in ("any", "k_of_n", "weighted"):
        raise ConfigError(
            f"{where}: fusion.mode must be any, k_of_n or weighted, got {cfg.fusion.mode!r}"
        )
    if cfg.batch_size < 1:
        raise ConfigError(f"{where}: batch_size must be >= 1, got {cfg.batch_size!r}")
    if cfg.executor not in ("local", "ray"):
        raise ConfigError(f"{where}: executor must be 'local' or 'ray', got {cfg.executor!r}")
    addr = cfg.ray_address
    if addr and addr != "auto" and not addr.startswith("ray://") and ":" not in addr:
        raise ConfigError(
            f"{where}: ray_address must be 'auto', 'ray://host:port' or 'host:port', got {cfg.ray_address!r}"
        )
    if not 0.0 <= cfg.min_coverage <= 1.0:
        raise ConfigError(f"{where}: min_coverage must be in [0, 1], got {cfg.min_coverage!r}")
    if cfg.nominal and cfg.models:
        raise ConfigError(f"{where}: give either nominal or models, not both")
    validate_describe(cfg.describe, where)
    validate_detect(cfg.detect, where)


def validate_describe(d: DescribeConfig, where: str = "config") -> None:
    """The ``[describe]`` section: tolerance, labels file, JSON field mapping."""
    if not isinstance(d.tolerance_ms, (int, float)) or d.tolerance_ms < 0:
        raise ConfigError(
            f"{where}: describe.tolerance_ms must be >= 0 (0 = from the log), got {d.tolerance_ms!r}"
        )
    if d.match not in ("auto", "stamp", "log_time"):
        raise ConfigError(
            f"{where}: describe.match must be auto, stamp or log_time, got {d.match!r}"
        )
    if d.labels and not Path(d.labels).is_file():
        raise ConfigError(f"{where}: describe.labels {d.labels!r}: no such labels file")
    if not isinstance(d.json, Mapping):
        raise ConfigError(f"{where}: [describe.json] must be a table, got {d.json!r}")
    for key in ("labels", "json_map", "match"):
        if key in d.options:
            raise ConfigError(
                f"{where}: describe.options.{key}: set it as [describe] "
                f"{'json' if key == 'json_map' else key} instead"
            )
    from logscan.describe.semantics import JsonMap
    from logscan.errors import DescribeError

    try:
        JsonMap.from_mapping(d.json)
    except DescribeError as err:
        raise ConfigError(f"{where}: {err}") from err


def detect_from_mapping(data: Any, where: str) -> DetectConfig:
    """The ``[detect]`` table: scalar settings plus one sub-table per detector."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: must be a table, got {data!r}")
    scalars = {f.name for f in fields(DetectConfig)} - {"detectors"}
    kwargs: dict[str, Any] = {}
    tables: dict[str, dict[str, Any]] = {}
    for key, value in data.items():
        if key in scalars:
            kwargs[key] = value
        elif isinstance(value, Mapping):
            tables[str(key)] = {
                str(k): tuple(v) if isinstance(v, list) else v for k, v in value.items()
            }
        else:
            raise ConfigError(
                f"{where}: unknown setting {key!r} (known: {', '.join(sorted(scalars))}, "
                "or a [detect.<detector>] table)"
            )
    return DetectConfig(**kwargs, detectors=tables)


def validate_detect(d: DetectConfig, where: str = "config") -> None:
    """The ``[detect]`` section: 0 < quantile < 1, the calibration share, and each
    ``[detect.<name>]`` table against the detector registry (names, options, values)."""
    q = d.quantile
    if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0.0 < q < 1.0:
        raise ConfigError(f"{where}: detect.quantile must be a number with 0 < q < 1, got {q!r}")
    f = d.calibration_fraction
    if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 < f <= 0.5:
        raise ConfigError(
            f"{where}: detect.calibration_fraction must be a number in (0, 0.5], got {f!r}"
        )
    if not d.detectors:
        return
    from logscan.detectors.registry import DETECTORS
    from logscan.errors import DetectorError

    for name, table in d.detectors.items():
        if name not in DETECTORS:
            raise ConfigError(
                f"{where}: [detect.{name}]: unknown detector {name!r} "
                f"(known: {', '.join(sorted(DETECTORS))})"
            )
        try:
            DETECTORS[name].from_config(table)
        except DetectorError as err:
            raise ConfigError(f"{where}: [detect.{name}]: {err}") from err


__all__ = [
    "DEFAULT_PROFILES",
    "PROFILES",
    "DescribeConfig",
    "DetectConfig",
    "FusionConfig",
    "IntervalConfig",
    "LLMConfig",
    "ProfileConfig",
    "ScanConfig",
    "config_from_mapping",
    "detect_from_mapping",
    "load_config",
    "validate",
    "validate_describe",
    "validate_detect",
]
