from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from logscan.config import (
    SELECTED_MODEL,
    ConfigDeprecationWarning,
    ScanConfig,
    llm_overrides,
    load_config,
)
from logscan.describe.options import AnnotationsOptions, OwlViTOptions
from logscan.errors import ConfigError
from logscan.llm.options import LlamaCppOptions, LocalOptions, OpenAIOptions

URL = "http://127.0.0.1:8000/v1"


def write(tmp_path: Path, text: str, name: str = "logscan.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_config_defaults_are_the_papers_protocol() -> None:
    cfg = load_config()
    assert cfg.rate_hz == 2.0
    assert cfg.profile == "auto"
    # no LLM by default: the embedded model adds nothing on the samples (README)
    assert cfg.llm.backend == "none"
    assert cfg.detectors_for("driving") == (
        "embedding",
        "combination",
        "state",
        "mahalanobis",
        "scod",
    )
    assert cfg.detectors_for("manipulation") == ("embedding", "resemblance", "autoencoder")
    # the contextual detectors fused where they helped the development corpus
    assert cfg.fused_for("driving") == ("embedding", "combination", "state", "llm")
    assert cfg.fused_for("manipulation") == ("embedding", "resemblance", "llm")


def test_load_config_reads_plugin_tables_and_applies_overrides(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        f"""
[scan]
rate_hz = 4.0
detectors = ["embedding"]

[llm]
backend = "openai"
ensemble = 3

[llm.openai]
base_url = "{URL}"
model = "qwen"
api_key_env = "MY_KEY"

[llm.local]
n_ctx = 2048

[fusion]
mode = "k_of_n"
k = 2

[profiles.driving]
fused = ["embedding"]
""",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new layout warns about nothing
        cfg = load_config(path, {"scan.rate_hz": 1.0, "llm.openai.model": None})
    assert cfg.rate_hz == 1.0  # the command line wins
    openai = cfg.llm.plugin_options()
    assert isinstance(openai, OpenAIOptions)
    assert (openai.base_url, openai.model, openai.api_key_env) == (URL, "qwen", "MY_KEY")
    # each table is its own backend's, validated by its type; untouched ones are defaults
    assert cfg.llm.plugin_options("local") == LocalOptions(n_ctx=2048)
    assert cfg.llm.plugin_options("llamacpp") == LlamaCppOptions()
    assert cfg.llm.ensemble == 3
    assert cfg.detectors_for("driving") == ("embedding",)
    assert cfg.fusion.mode == "k_of_n"
    assert cfg.fused_for("driving") == ("embedding",)
    assert cfg.fused_for("manipulation") == ("embedding", "resemblance", "llm")
    # nested dotted overrides reach a plugin table
    cfg = load_config(path, {"llm.openai.model": "other", "llm.local.mode": "generate"})
    assert cfg.llm.plugin_options().model == "other"
    assert cfg.llm.plugin_options("local").mode == "generate"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[scan]\nrate = 2\n", "unknown setting 'rate'"),
        ("[nonsense]\nx = 1\n", "unknown section"),
        ("[scan]\nrate_hz = -1\n", "rate_hz must be > 0"),
        ("[llm]\nbackend = 'openai'\n", r"needs \[llm.openai\] base_url and model"),
        (
            "[llm]\nbackend = 'llama'\n",
            r"llm.backend = 'llama' is not a known LLM backend "
            r"\(valid: 'none', 'openai', 'local', 'llamacpp'\)",
        ),
        (
            "[describe]\ndescriber = 'yolo'\n",
            r"describe.describer = 'yolo' is not a known describer "
            r"\(valid: 'annotations', 'owlvit', 'relations', 'vlm'\)",
        ),
        ("[describe]\ndescriber = 'owlvit'\n", r"needs \[describe.owlvit\] weights"),
        ("[describe]\ndescriber = 'vlm'\n", r"needs \[describe.vlm\] model"),
        ("[llm.openai]\ncolour = 'red'\n", r"\[llm.openai\]: unknown setting 'colour' \(valid: "),
        ("[llm.openai]\nstructured = 'yaml'\n", r"\[llm.openai\]: structured must be auto"),
        ("[llm.openai]\nbase_url = 'ftp://x'\n", r"\[llm.openai\]: base_url must be an http"),
        ("[llm.local]\nmode = 'chat'\n", r"\[llm.local\]: mode must be 'score' or 'generate'"),
        ("[llm.llamacpp]\nn_ctx = 'big'\n", r"\[llm.llamacpp\] n_ctx: must be a number"),
        ("[describe.owlvit]\nthreshold = 3\n", r"\[describe.owlvit\]: threshold must be in"),
        ("[describe.annotations]\nmatch = 'nearest'\n", r"\[describe.annotations\]: match must"),
        (
            "[describe.annotations.json]\ncolour = 'x'\n",
            r"\[describe.annotations\]: .*unknown key 'colour'",
        ),
        ("[llm]\nkeep_goin = true\n", r"unknown setting 'keep_goin' .*tables: \[llm.openai\]"),
        ("[scan\n", "invalid TOML"),
    ],
)
def test_load_config_rejects_bad_files_naming_the_file(
    tmp_path: Path, text: str, match: str
) -> None:
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert "bad.toml" in str(info.value)
    assert "\n" not in str(info.value)


def test_load_config_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.toml")


def test_options_go_only_to_their_own_plugin(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
[describe]
describer = "annotations"
[describe.annotations]
topic = "/perception/{camera}/scene"
match = "stamp"
[describe.owlvit]
weights = "/models/owlv2"
objects = ["cone", "deer"]
""",
    )
    cfg = load_config(path)
    assert cfg.describe.plugin_options() == AnnotationsOptions(
        topic="/perception/{camera}/scene", match="stamp"
    )
    owl = cfg.describe.plugin_options("owlvit")
    assert owl == OwlViTOptions(weights="/models/owlv2", objects=("cone", "deer"))
    assert not hasattr(owl, "topic")  # the annotations options are not the owlvit ones


def test_old_flat_keys_still_work_with_one_warning_naming_the_new_keys(tmp_path: Path) -> None:
    labels = write(tmp_path, "car\nperson\n", "labels.txt")
    path = write(
        tmp_path,
        f"""
[llm]
backend = "openai"
base_url = "{URL}"
model = "qwen"
breaker_threshold = 5

[describe]
labels = "{labels}"
tolerance_ms = 40

[describe.json]
label = "obj.type"
""",
        "old.toml",
    )
    with pytest.warns(ConfigDeprecationWarning) as record:
        cfg = load_config(path)
    assert len(record) == 1  # ONE warning for the whole file
    msg = str(record[0].message)
    assert "old.toml" in msg
    for moved in (
        "[llm] base_url is now [llm.openai] base_url",
        "[llm] breaker_threshold is now [llm.openai] breaker_threshold",
        "[describe] labels is now [describe.annotations] labels",
        "[describe] json is now [describe.annotations] json",
    ):
        assert moved in msg
    openai = cfg.llm.plugin_options()
    assert (openai.base_url, openai.model, openai.breaker_threshold) == (URL, "qwen", 5)
    ann = cfg.describe.plugin_options("annotations")
    assert (ann.labels, ann.tolerance_ms, dict(ann.json)) == (
        str(labels),
        40,
        {"label": "obj.type"},
    )
    # the readers callers of the flat keys use keep answering
    assert (cfg.llm.base_url, cfg.llm.model) == (URL, "qwen")


def test_old_model_path_goes_to_the_configured_embedded_backend(tmp_path: Path) -> None:
    for backend, table in (("llamacpp", "llamacpp"), ("local", "local"), ("none", "local")):
        path = write(tmp_path, f"[llm]\nbackend = '{backend}'\nmodel_path = 'm.gguf'\n")
        with pytest.warns(ConfigDeprecationWarning, match=rf"\[llm.{table}\] model_path"):
            cfg = load_config(path)
        assert cfg.llm.plugin_options(table).model_path == "m.gguf"


def test_old_describe_options_go_to_the_configured_describers_table(tmp_path: Path) -> None:
    path = write(tmp_path, "[describe]\ndescriber = 'vlm'\n[describe.options]\nmodel = 'llava'\n")
    with pytest.warns(ConfigDeprecationWarning, match=r"\[describe.options\] is now"):
        cfg = load_config(path)
    assert cfg.describe.plugin_options().model == "llava"


def test_a_key_set_both_flat_and_in_its_table_is_an_error(tmp_path: Path) -> None:
    path = write(tmp_path, f"[llm]\nmodel = 'a'\n[llm.openai]\nmodel = 'b'\nbase_url = '{URL}'\n")
    with pytest.raises(ConfigError, match=r"\[llm\] model and \[llm.openai\] model are both set"):
        load_config(path)


def test_old_dotted_overrides_warn_once_and_work() -> None:
    with pytest.warns(ConfigDeprecationWarning) as record:
        cfg = load_config(None, {"llm.backend": "openai", "llm.base_url": URL, "llm.model": "m"})
    assert len(record) == 1
    assert cfg.llm.plugin_options().base_url == URL


def test_llm_flags_map_onto_the_backends_own_options(tmp_path: Path) -> None:
    cfg = load_config(None, llm_overrides(URL, "qwen"))
    assert cfg.llm.backend == "openai"
    assert (cfg.llm.plugin_options().base_url, cfg.llm.plugin_options().model) == (URL, "qwen")
    # --llm-model means the model of whichever backend is chosen: a GGUF for an embedded one
    cfg = load_config(None, llm_overrides("llamacpp", "big.gguf"))
    assert cfg.llm.plugin_options().model_path == "big.gguf"
    assert cfg.llm.plugin_options("openai").model == ""
    # ... also when the backend comes from the config file
    path = write(tmp_path, f"[llm]\nbackend = 'openai'\n[llm.openai]\nbase_url = '{URL}'\n")
    assert load_config(path, llm_overrides(None, "m2")).llm.plugin_options().model == "m2"
    assert llm_overrides(None, None) == {}
    assert llm_overrides("none", None) == {"llm.backend": "none"}
    assert SELECTED_MODEL in llm_overrides(None, "x")


def test_llm_flags_reject_unknown_backends_and_a_model_without_one() -> None:
    with pytest.raises(ConfigError, match=r"llm.backend = 'gpt' is not a known LLM backend"):
        load_config(None, llm_overrides("gpt", None))
    with pytest.raises(ConfigError, match="needs an LLM backend"):
        load_config(None, llm_overrides(None, "qwen"))


def test_scan_config_to_dict_is_json_ready() -> None:
    cfg = load_config(None, llm_overrides(URL, "qwen"))
    data = json.loads(json.dumps(cfg.to_dict()))
    assert data["llm"]["backend"] == "openai"
    assert data["llm"]["plugins"]["openai"]["model"] == "qwen"
    assert "api_key" not in json.dumps(data).replace("api_key_env", "")
    assert json.loads(json.dumps(ScanConfig().to_dict()))["llm"]["backend"] == "none"


def test_cascade_defaults_on_for_an_embedded_backend_only() -> None:
    for embedded in ("local", "llamacpp"):  # ~0.1-0.3 s per description
        assert load_config(None, {"llm.backend": embedded}).cascade is True
    assert load_config().cascade is False  # the default runs no LLM
    assert load_config(None, llm_overrides(URL, "m")).cascade is False
    assert load_config(None, {"llm.cascade": False}).cascade is False
    assert load_config(None, {**llm_overrides(URL, "m"), "llm.cascade": True}).cascade is True


def test_validating_every_plugin_table_imports_no_model_library(tmp_path: Path) -> None:
    """Names and tables are checked against the registries without torch or transformers."""
    path = write(
        tmp_path,
        f"""
[llm]
backend = "local"
[llm.openai]
base_url = "{URL}"
[llm.local]
n_ctx = 1024
[llm.llamacpp]
mode = "generate"
[describe]
describer = "vlm"
[describe.vlm]
model = "llava"
[describe.owlvit]
weights = "w"
[describe.annotations]
match = "stamp"
""",
    )
    code = (
        "import sys; from logscan.config import load_config; "
        f"c = load_config({str(path)!r}); c.cascade; "
        "heavy = [m for m in ('torch', 'transformers', 'cv2', 'httpx') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_config_logscan_llm_check_suggests_loads_as_is(tmp_path: Path) -> None:
    from logscan.llm.doctor import CheckReport, ModeResult

    report = CheckReport(
        base_url=URL,
        model="qwen",
        key_sent=True,
        api_key_env="MY_KEY",
        modes=[ModeResult(mode="json_object", readable=True, logprobs=True)],
    )
    path = write(tmp_path, report.config_toml())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no deprecated key in what logscan itself suggests
        opts = load_config(path).llm.plugin_options()
    assert (opts.base_url, opts.model, opts.structured, opts.logprobs, opts.api_key_env) == (
        URL,
        "qwen",
        "json_object",
        True,
        "MY_KEY",
    )


@pytest.mark.parametrize(
    ("doc", "heading"),
    [("README.md", "### Configuration"), ("docs/configuration.md", "# Configuration")],
)
def test_the_documented_configuration_examples_load_without_a_warning(
    tmp_path: Path, doc: str, heading: str
) -> None:
    text = (Path(__file__).resolve().parents[1] / doc).read_text(encoding="utf-8")
    section = text.split(heading, 1)[1]
    block = section.split("```toml\n", 1)[1].split("```", 1)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cfg = load_config(write(tmp_path, block))
    assert cfg.llm.backend == "openai" and cfg.llm.plugin_options().model
    assert cfg.describe.describer == "relations"
    assert cfg.describe.plugin_options("annotations").match == "auto"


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
calibration_groups = "camera"

[detect.mahalanobis]
n_components = 16

[detect.autoencoder]
size = 32
quantile = 0.9
"""
    )
    cfg = load_config(path)
    assert cfg.detect.quantile == 0.99 and cfg.detect.calibration_fraction == 0.2
    assert (
        cfg.detect.calibration_groups == "camera"
        and load_config().detect.calibration_groups == "log"
    )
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
        (
            '[detect]\ncalibration_groups = "drive"',
            r"calibration_groups must be one of log, camera, none, got 'drive'",
        ),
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
