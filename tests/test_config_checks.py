"""The plugged sections' checks against the registries (``config_checks``)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from logscan.config import ScanConfig
from logscan.config_checks import validate_detect, validate_sections
from logscan.describe.relations import RelationsOptions
from logscan.errors import ConfigError


def test_the_default_sections_pass() -> None:
    cfg = ScanConfig()
    validate_sections(cfg.llm, cfg.describe, cfg.detect, "x.toml")


@pytest.mark.parametrize(
    ("section", "change", "match"),
    [
        ("llm", {"backend": "nope"}, r"x\.toml: llm\.backend = 'nope'"),
        ("llm", {"concurrency": 0}, r"x\.toml: llm\.concurrency must be an integer >= 1"),
        ("llm", {"capabilities_ttl_s": -1.0}, r"x\.toml: llm\.capabilities_ttl_s must be >= 0"),
        ("describe", {"describer": "yolo"}, r"x\.toml: describe\.describer = 'yolo'"),
        ("detect", {"quantile": 1.0}, r"x\.toml: detect\.quantile must be a number"),
    ],
)
def test_each_bad_value_is_one_error_naming_the_file_and_the_key(
    section: str, change: dict, match: str
) -> None:
    cfg = ScanConfig()
    parts = {"llm": cfg.llm, "describe": cfg.describe, "detect": cfg.detect}
    parts[section] = replace(parts[section], **change)
    with pytest.raises(ConfigError, match=match):
        validate_sections(parts["llm"], parts["describe"], parts["detect"], "x.toml")


def test_a_detector_table_is_checked_by_the_detector_itself() -> None:
    detect = replace(ScanConfig().detect, detectors={"combination": {"passive": "cone"}})
    with pytest.raises(ConfigError, match=r"\[detect\.combination\]: .*passive must be a list"):
        validate_detect(detect, "x.toml")
    with pytest.raises(ConfigError, match=r"unknown detector 'nope'"):
        validate_detect(replace(detect, detectors={"nope": {}}), "x.toml")


def test_a_state_must_be_holdable_as_long_as_the_detectors_wait_for_it() -> None:
    cfg = ScanConfig()
    short = replace(cfg.describe, plugins={"relations": RelationsOptions(hold_s=0.5)})
    with pytest.raises(ConfigError, match=r"\[detect\.state\] persist_s = 1\.0 is longer than"):
        validate_sections(cfg.llm, short, cfg.detect, "x.toml")
    waits = replace(cfg.detect, detectors={"state": {"persist_s": 0.5}})
    validate_sections(cfg.llm, short, waits, "x.toml")
    # combination judges no state unless asked to
    pairs = replace(waits, detectors={"state": {"persist_s": 0.5}, "combination": {}})
    validate_sections(cfg.llm, short, pairs, "x.toml")
    both = replace(waits, detectors={"state": {"persist_s": 0.5}, "combination": {"states": True}})
    with pytest.raises(ConfigError, match=r"\[detect\.combination\] persist_s"):
        validate_sections(cfg.llm, short, both, "x.toml")


def test_the_default_hold_covers_the_default_persistence() -> None:
    from logscan.detectors.things import DEFAULT_PERSIST_S

    assert RelationsOptions().hold_s >= DEFAULT_PERSIST_S
