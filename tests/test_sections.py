"""logscan.sections: the plugged config sections live at the bottom layer, config re-exports them."""

from __future__ import annotations

import subprocess
import sys

import pytest

import logscan.config
from logscan.describe.registry import DESCRIBERS
from logscan.errors import ConfigError
from logscan.llm.registry import BACKENDS
from logscan.llm.registry import NO_BACKEND as LLM_NO_BACKEND
from logscan.sections import NO_BACKEND, DescribeConfig, LLMConfig


def test_config_reexports_the_sections_themselves() -> None:
    assert logscan.config.DescribeConfig is DescribeConfig
    assert logscan.config.LLMConfig is LLMConfig
    assert LLM_NO_BACKEND == NO_BACKEND == LLMConfig().backend
    url = "http://127.0.0.1:1"
    cfg = logscan.config.load_config(
        None, {"llm.backend": "openai", "llm.openai.base_url": url, "llm.openai.model": "m"}
    )
    assert type(cfg.llm) is LLMConfig and type(cfg.describe) is DescribeConfig
    assert cfg.llm.plugin_options().base_url == url == cfg.llm.base_url  # flat reader too
    assert "REGISTRY" not in cfg.to_dict()["llm"]  # a class constant, not a setting


@pytest.mark.parametrize("name", sorted(DESCRIBERS))
def test_describe_defaults_come_from_the_describer_registry(name: str) -> None:
    assert type(DescribeConfig(describer=name).plugin_options()) is DESCRIBERS.options_type(name)


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_llm_defaults_come_from_the_backend_registry(name: str) -> None:
    assert type(LLMConfig().plugin_options(name)) is BACKENDS.options_type(name)


def test_an_unregistered_plugin_name_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown describer 'nope'"):
        DescribeConfig(describer="nope").plugin_options()


def test_importing_the_sections_imports_no_stage_and_no_config() -> None:
    code = (
        "import sys, logscan.sections; "
        "bad = [m for m in sys.modules if m.split('.')[:2] in (['logscan', 'config'], "
        "['logscan', 'llm'], ['logscan', 'describe'])]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
