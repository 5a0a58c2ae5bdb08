from __future__ import annotations

from pathlib import Path

import pytest

from logscan.config import ScanConfig, load_config
from logscan.errors import ConfigError


def test_load_config_defaults_are_the_papers_protocol() -> None:
    cfg = load_config()
    assert cfg.rate_hz == 2.0
    assert cfg.profile == "auto"
    # no LLM by default: the embedded model adds nothing on the samples (README)
    assert cfg.llm.backend == "none"
    assert cfg.detectors_for("driving") == ("embedding", "mahalanobis", "scod")
    assert cfg.detectors_for("manipulation") == ("embedding", "autoencoder")


def test_load_config_reads_toml_and_applies_overrides(tmp_path: Path) -> None:
    path = tmp_path / "logscan.toml"
    path.write_text(
        """
[scan]
rate_hz = 4.0
detectors = ["embedding"]

[llm]
backend = "openai"
base_url = "http://127.0.0.1:8000/v1"
model = "qwen"
api_key_env = "MY_KEY"

[fusion]
mode = "k_of_n"
k = 2

[profiles.driving]
fused = ["embedding"]
"""
    )
    cfg = load_config(path, {"scan.rate_hz": 1.0, "llm.model": None})
    assert cfg.rate_hz == 1.0  # the command line wins
    assert cfg.llm.model == "qwen"  # None means "not given"
    assert cfg.llm.api_key_env == "MY_KEY"
    assert cfg.detectors_for("driving") == ("embedding",)
    assert cfg.fusion.mode == "k_of_n"
    assert cfg.fused_for("driving") == ("embedding",)
    assert cfg.fused_for("manipulation") == ("embedding", "llm")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[scan]\nrate = 2\n", "unknown setting 'rate'"),
        ("[nonsense]\nx = 1\n", "unknown section"),
        ("[scan]\nrate_hz = -1\n", "rate_hz must be > 0"),
        ("[llm]\nbackend = 'openai'\n", "needs llm.base_url"),
        ("[llm]\nbackend = 'llama'\n", "none, local, llamacpp or openai"),
        ("[scan\n", "invalid TOML"),
    ],
)
def test_load_config_rejects_bad_files_naming_the_file(
    tmp_path: Path, text: str, match: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert "bad.toml" in str(info.value)


def test_load_config_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.toml")


def test_scan_config_to_dict_is_json_ready() -> None:
    import json

    data = ScanConfig().to_dict()
    assert json.loads(json.dumps(data))["llm"]["backend"] == "none"
    assert "api_key" not in json.dumps(data).replace("api_key_env", "")


def test_cascade_defaults_on_for_the_embedded_model_only() -> None:
    for embedded in ("local", "llamacpp"):  # ~0.1-0.3 s per description
        assert load_config(None, {"llm.backend": embedded}).cascade is True
    assert load_config().cascade is False  # the default runs no LLM
    assert (
        load_config(
            None, {"llm.backend": "openai", "llm.base_url": "http://127.0.0.1:1/v1"}
        ).cascade
        is False
    )
    assert load_config(None, {"llm.cascade": False}).cascade is False
    assert (
        load_config(
            None, {"llm.backend": "openai", "llm.base_url": "http://x/v1", "llm.cascade": True}
        ).cascade
        is True
    )


# -- [detect] ----------------------------------------------------------------------------------
def test_detect_section_defaults_and_toml(tmp_path: Path) -> None:
    assert load_config().detect.quantile == 0.95
    assert load_config().detect.calibration_fraction == 0.25
    path = tmp_path / "logscan.toml"
    path.write_text(
        """
[detect]
quantile = 0.99
calibration_fraction = 0.2

[detect.mahalanobis]
n_components = 16

[detect.autoencoder]
size = 32
quantile = 0.9
"""
    )
    cfg = load_config(path)
    assert cfg.detect.quantile == 0.99 and cfg.detect.calibration_fraction == 0.2
    assert dict(cfg.detect.detectors) == {
        "mahalanobis": {"n_components": 16},
        "autoencoder": {"size": 32, "quantile": 0.9},
    }
    assert load_config(path, {"detect.quantile": 0.9}).detect.quantile == 0.9
    assert cfg.to_dict()["detect"]["detectors"]["mahalanobis"] == {"n_components": 16}


@pytest.mark.parametrize(
    ("toml", "match"),
    [
        ("[detect]\nquantile = 1.0", r"detect.quantile must be a number with 0 < q < 1, got 1.0"),
        ("[detect]\nquantile = 0", r"detect.quantile must be a number with 0 < q < 1, got 0"),
        ("[detect]\nquantile = true", r"detect.quantile must be .* got True"),
        ('[detect]\nquantile = "0.9"', r"detect.quantile must be .* got '0.9'"),
        (
            "[detect]\ncalibration_fraction = 0.7",
            r"calibration_fraction must be a number in \(0, 0.5\]",
        ),
        ("[detect]\nquantlie = 0.9", r"\[detect\]: unknown setting 'quantlie'"),
        ("[detect.mahalanobiss]\nn_components = 3", r"\[detect.mahalanobiss\]: unknown detector"),
        ("[detect.scod]\nkk = 3", r"\[detect.scod\]: detector 'scod': unknown option\(s\) 'kk'"),
        ("[detect.autoencoder]\nsize = 30", r"\[detect.autoencoder\]: autoencoder: size 30"),
        (
            "[detect.embedding]\nquantile = 1.5",
            r"\[detect.embedding\]: detector 'embedding': quantile",
        ),
    ],
)
def test_detect_section_rejects_bad_values_naming_the_file(
    tmp_path: Path, toml: str, match: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(toml + "\n")
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert str(path) in str(info.value)
