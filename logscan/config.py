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

from logscan.config_checks import validate_detect, validate_sections
from logscan.config_compat import ConfigDeprecationWarning, migrate, warn_moved
from logscan.describe.registry import DESCRIBERS
from logscan.errors import ConfigError
from logscan.llm.registry import BACKENDS, NO_BACKEND, backend_class
from logscan.registry import Registry, option_names, parse_options
from logscan.sections import (  # plugged sections: bottom layer
    EXECUTORS,
    PROFILES,
    DescribeConfig,
    DetectConfig,
    LLMConfig,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class FusionConfig:
    """``[fusion]``: how the fused detectors' flags become one flag per frame (the scan
    fuses with it as it is: :func:`logscan.pipeline.policies.fuse_scored`)."""

    mode: Literal["any", "k_of_n", "weighted"] = "any"
    k: int = 2
    weights: Mapping[str, float] = field(default_factory=dict)
    weighted_threshold: float = 0.5
    #: Detectors whose flags are fused; empty = the profile's default.
    detectors: tuple[str, ...] = ()


@dataclass(frozen=True)
class IntervalConfig:
    max_gap_frames: int = 1
    min_frames: int = 1


@dataclass(frozen=True)
class ProfileConfig:
    detectors: tuple[str, ...]
    fused: tuple[str, ...]


DEFAULT_PROFILES: Mapping[str, ProfileConfig] = {
    # Driving: the paper's image baselines beside the text detectors. ``state`` is fused
    # since corpus v4: with its state held for 1 s, and off the ego lane judged by motion
    # alone, it raised the development split's TPR without lowering its TNR
    # (docs/results.md).
    "driving": ProfileConfig(
        detectors=("embedding", "combination", "state", "mahalanobis", "scod"),
        fused=("embedding", "combination", "state", "llm"),
    ),
    # Manipulation: the paper's autoencoder baseline beside the text detectors.
    "manipulation": ProfileConfig(
        detectors=("embedding", "resemblance", "autoencoder"),
        fused=("embedding", "resemblance", "llm"),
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
    #: The frame index (``RUN/index/``) that ``logscan find`` searches.
    index: bool = True
    #: Where per-log compute runs: "local" (this process) or "ray" (a Ray cluster).
    executor: str = "local"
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
            cls = backend_class(self.llm)
            return cls is not None and cls.embedded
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

#: Override key for "the model of the configured backend" (``--llm-model``): each backend
#: names the option it means (``model`` for a server, ``model_path`` for an embedded model).
SELECTED_MODEL = "llm.*.model"


def _build(cls: type, data: Mapping[str, Any], where: str, tables: str = "") -> Any:
    known = {f.name: f for f in fields(cls) if f.name != "plugins"}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            extra = f"; tables: {tables}" if tables else ""
            raise ConfigError(
                f"{where}: unknown setting {key!r} (known: {', '.join(sorted(known))}{extra})"
            )
        if isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ConfigError(f"{where}: {err}") from err


def _build_plugged(
    cls: type, registry: Registry[Any], name_key: str, raw: Any, where: str, section: str
) -> Any:
    """A section with one option table per plugin (``[llm]`` + ``[llm.openai]`` ...)."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where} [{section}]: must be a table, got {raw!r}")
    tables = {k: v for k, v in raw.items() if k in registry}
    flat = {k: v for k, v in raw.items() if k not in tables}
    names = ", ".join(f"[{section}.{n}]" for n in registry.names())
    cfg = _build(cls, flat, f"{where} [{section}]", tables=names)
    extra = (NO_BACKEND,) if section == "llm" else ()
    registry.check(getattr(cfg, name_key), f"{section}.{name_key}", where, extra=extra)
    plugins: dict[str, Any] = {
        name: parse_options(registry.options_type(name), table, f"{where} [{section}.{name}]")
        for name, table in tables.items()
    }
    return replace(cfg, plugins=plugins)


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


def _takes(backend: str, key: str) -> bool:
    """Whether ``[llm.<backend>]`` has option ``key`` (imports only the options type)."""
    return backend in BACKENDS and key in option_names(BACKENDS.options_type(backend))


def config_from_mapping(data: Mapping[str, Any], where: str = "config") -> ScanConfig:
    """Build a :class:`ScanConfig` from a parsed TOML mapping (``[scan]`` + sections).

    Old flat ``[llm]`` / ``[describe]`` keys are moved to their tables with one
    :class:`ConfigDeprecationWarning`.
    """
    data = _copy(data)
    moved = migrate(data, where, _takes, NO_BACKEND)
    cfg = _from_clean(data, where)
    warn_moved(where, moved)
    return cfg


def _copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _from_clean(data: dict[str, Any], where: str) -> ScanConfig:
    top: dict[str, Any] = dict(data.pop("scan", {}))
    if "llm" in data:
        top["llm"] = _build_plugged(LLMConfig, BACKENDS, "backend", data.pop("llm"), where, "llm")
    if "describe" in data:
        top["describe"] = _build_plugged(
            DescribeConfig, DESCRIBERS, "describer", data.pop("describe"), where, "describe"
        )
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


def _nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted overrides (``"llm.openai.model": "m"``, ``"rate_hz": 2``) as nested tables."""
    out: dict[str, Any] = {}
    for dotted, value in overrides.items():
        if value is None or dotted == SELECTED_MODEL:
            continue
        parts = dotted.split(".")
        if len(parts) == 1:
            parts = ["scan", *parts]
        target = out
        for part in parts[:-1]:
            target = target.setdefault(part, {})
        target[parts[-1]] = value
    return out


def _merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def load_config(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> ScanConfig:
    """Read ``path`` (TOML) if given, then apply dotted ``overrides`` (``"llm.backend": "openai"``).

    ``None`` values mean "not given". ``"llm.*.model"`` (:data:`SELECTED_MODEL`)
    sets the model option of whichever backend is configured.
    """
    data: dict[str, Any] = {}
    where = "config"  # defaults and overrides (the command line), no file
    if path is not None:
        where = repr(str(path))
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"{where}: config file not found") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{where}: invalid TOML: {err}") from err
    moved = migrate(data, where, _takes, NO_BACKEND)
    overrides = dict(overrides or {})
    nested = _nest(overrides)
    backend = str(data.get("llm", {}).get("backend", NO_BACKEND))
    moved += migrate(nested, "overrides", _takes, backend)
    _merge(data, nested)
    model = overrides.get(SELECTED_MODEL)
    if model is not None:
        llm = data.setdefault("llm", {})
        name = str(llm.get("backend", NO_BACKEND))
        BACKENDS.check(name, "llm.backend", where, extra=(NO_BACKEND,))
        if name == NO_BACKEND:
            raise ConfigError(f"{where}: a model ({model!r}) needs an LLM backend (--llm ...)")
        llm.setdefault(name, {})[BACKENDS[name].model_option] = model
    cfg = _from_clean(data, where)
    warn_moved(where, moved)
    return cfg


def llm_overrides(llm: str | None, llm_model: str | None) -> dict[str, Any]:
    """``--llm none|local|llamacpp|openai|URL`` and ``--llm-model`` as config overrides.

    A URL selects the ``openai`` backend with that ``base_url``; a name must be
    registered (or ``none``); the model goes to the chosen backend's own option
    (``model`` of a server, ``model_path`` of an embedded backend).
    """
    out: dict[str, Any] = {}
    if llm:
        if llm.startswith(("http://", "https://")):
            out["llm.backend"] = "openai"
            out["llm.openai.base_url"] = llm
        else:  # checked against the registry by load_config, with the valid names
            out["llm.backend"] = llm
    if llm_model:
        out[SELECTED_MODEL] = llm_model
    return out


def validate(cfg: ScanConfig, where: str = "config") -> None:
    """Every value of ``cfg``: the scan's own here, the plugged sections' by
    :func:`~logscan.config_checks.validate_sections`; a bad one raises ConfigError."""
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
    if cfg.fusion.mode not in ("any", "k_of_n", "weighted"):
        raise ConfigError(
            f"{where}: fusion.mode must be any, k_of_n or weighted, got {cfg.fusion.mode!r}"
        )
    if cfg.batch_size < 1:
        raise ConfigError(f"{where}: batch_size must be >= 1, got {cfg.batch_size!r}")
    EXECUTORS.check(cfg.executor, "scan.executor", where)
    addr = cfg.ray_address
    if addr and addr != "auto" and not addr.startswith("ray://") and ":" not in addr:
        raise ConfigError(
            f"{where}: ray_address must be 'auto', 'ray://host:port' or 'host:port', got {cfg.ray_address!r}"
        )
    if not 0.0 <= cfg.min_coverage <= 1.0:
        raise ConfigError(f"{where}: min_coverage must be in [0, 1], got {cfg.min_coverage!r}")
    if cfg.nominal and cfg.models:
        raise ConfigError(f"{where}: give either nominal or models, not both")
    validate_sections(cfg.llm, cfg.describe, cfg.detect, where)


__all__ = [
    "DEFAULT_PROFILES",
    "PROFILES",
    "SELECTED_MODEL",
    "ConfigDeprecationWarning",
    "DescribeConfig",
    "DetectConfig",
    "FusionConfig",
    "IntervalConfig",
    "LLMConfig",
    "ProfileConfig",
    "ScanConfig",
    "config_from_mapping",
    "detect_from_mapping",
    "llm_overrides",
    "load_config",
    "validate",
    "validate_detect",
]
