"""Checks of the plugged config sections (``[llm]``, ``[describe]``, ``[detect]``) against
the registries, run by :func:`logscan.config.validate` once the TOML and the overrides
are merged: each bad value is a :class:`ConfigError` naming where it came from (the
file, or ``config`` for defaults and the command line) and the key.
"""

from __future__ import annotations

from logscan.describe.registry import DESCRIBERS
from logscan.errors import ConfigError, DetectorError
from logscan.llm.registry import BACKENDS, NO_BACKEND, uses_llm
from logscan.registry import check_required
from logscan.sections import CALIBRATION_GROUPS, DescribeConfig, DetectConfig, LLMConfig


def validate_sections(
    llm: LLMConfig, describe: DescribeConfig, detect: DetectConfig, where: str = "config"
) -> None:
    """The plugged sections: each names a registered plugin, with the options it requires
    (``[llm.<backend>]``, ``[describe.<describer>]``), and valid values; ``[detect]`` by
    :func:`validate_detect`."""
    BACKENDS.check(llm.backend, "llm.backend", where, extra=(NO_BACKEND,))
    if uses_llm(llm):
        check_required(
            llm.plugin_options(), f"{where}: llm.backend = {llm.backend!r}", f"[llm.{llm.backend}]"
        )
    DESCRIBERS.check(describe.describer, "describe.describer", where)
    check_required(
        describe.plugin_options(),
        f"{where}: describe.describer = {describe.describer!r}",
        f"[describe.{describe.describer}]",
    )
    if not isinstance(llm.concurrency, int) or llm.concurrency < 1:
        raise ConfigError(
            f"{where}: llm.concurrency must be an integer >= 1, got {llm.concurrency!r}"
        )
    from logscan.llm.budget import Budget

    try:
        Budget.parse(llm.budget)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from err
    if llm.capabilities_ttl_s < 0:
        raise ConfigError(
            f"{where}: llm.capabilities_ttl_s must be >= 0, got {llm.capabilities_ttl_s!r}"
        )
    validate_detect(detect, where)
    _check_persistence(describe, detect, where)


def _check_persistence(describe: DescribeConfig, detect: DetectConfig, where: str) -> None:
    """A state must be able to be held as long as the context detectors wait for it: the
    relations stage counts held seconds up to its ``hold_s``."""
    written = describe.describer in describe.plugins or any(
        "persist_s" in detect.detectors.get(n, {}) for n in ("state", "combination")
    )
    if not written:
        return  # the defaults agree (tests/test_config_checks.py); no detector is imported
    hold = getattr(describe.plugin_options(), "hold_s", None)
    if hold is None:
        return
    from logscan.detectors.things import DEFAULT_PERSIST_S

    for name in ("state", "combination"):
        table = detect.detectors.get(name, {})
        if name == "combination" and not table.get("states"):
            continue  # pairs only: it reads no state
        persist = table.get("persist_s", DEFAULT_PERSIST_S)
        if isinstance(persist, (int, float)) and not isinstance(persist, bool) and persist > hold:
            raise ConfigError(
                f"{where}: [detect.{name}] persist_s = {persist} is longer than "
                f"[describe.{describe.describer}] hold_s = {hold}: no state would ever count"
            )


def validate_detect(d: DetectConfig, where: str = "config") -> None:
    """The ``[detect]`` section: 0 < quantile < 1, the calibration share, and each
    ``[detect.<name>]`` table against the detector registry (names, options, values:
    the detector is built from it, importing only that detector's module)."""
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
    from logscan.detectors.registry import DETECTORS  # (not loaded by a config without tables)

    for name in d.detectors:
        if name not in DETECTORS:
            raise ConfigError(
                f"{where}: [detect.{name}]: unknown detector {name!r} "
                f"(known: {', '.join(sorted(DETECTORS))})"
            )
        try:
            DETECTORS[name].from_config(d)
        except DetectorError as err:
            raise ConfigError(f"{where}: [detect.{name}]: {err}") from err


__all__ = ["validate_detect", "validate_sections"]
