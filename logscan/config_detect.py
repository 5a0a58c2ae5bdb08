"""The ``[detect]`` section: the calibration quantile and share, one table per detector.

Split from :mod:`logscan.config` (which re-exports it); validated against
``DETECTORS`` without importing a detector module until a table names one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from logscan.errors import ConfigError

#: The values of ``[detect] calibration_groups``.
CALIBRATION_GROUPS = ("log", "camera", "none")


@dataclass(frozen=True)
class DetectConfig:
    """``[detect]``: how detectors are calibrated, and one option table per detector."""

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
    #: ``[detect.<name>]`` tables: keyword options of that detector (e.g.
    #: ``[detect.mahalanobis] n_components = 16``); they may set ``quantile`` too.
    detectors: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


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
    if d.calibration_groups not in CALIBRATION_GROUPS:
        raise ConfigError(
            f"{where}: detect.calibration_groups must be one of "
            f"{', '.join(CALIBRATION_GROUPS)}, got {d.calibration_groups!r}"
        )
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


__all__ = ["CALIBRATION_GROUPS", "DetectConfig", "detect_from_mapping", "validate_detect"]
