"""``logscan llm check`` and the scan's LLM failure handling, through typer's CliRunner.

Real HTTP on 127.0.0.1 (tests/llm/fakeserver.py); the scans read two committed
sample logs and judge them with the LLM only (no nominal data, no detectors).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fakeserver import FakeLLMServer
from typer.testing import CliRunner

from logscan.cli import app

runner = CliRunner()
SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs" / "drive"
LOGS = ("anomalous_stop_sign_01.mcap", "nominal_stop_sign_01.mcap")
KEY_ENV = "LOGSCAN_CLI_LLM_KEY"


def test_llm_check_prints_what_works_and_the_config() -> None:
    with FakeLLMServer(flavour="llamacpp") as server:
        url = server.base_url
        result = runner.invoke(app, ["llm", "check", url])
    assert result.exit_code == 0, result.output
    assert "json_object_schema" in result.output
    assert 'structured = "json_object_schema"' in result.output
    assert f'base_url = "{url}"' in result.output and 'model = "smollm2"' in result.output


def test_llm_check_json_and_exit_1_with_the_reason() -> None:
    with FakeLLMServer(flavour="vllm") as server:
        ok = runner.invoke(app, ["llm", "check", server.base_url, "--json"])
        bad = runner.invoke(app, ["llm", "check", server.base_url, "--model", "nope"])
    assert ok.exit_code == 0 and json.loads(ok.stdout)["best_mode"] == "json_schema"
    assert bad.exit_code == 1
    assert "cannot serve the monitor" in bad.output and "model 'nope' is not served" in bad.output


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    root = tmp_path / "logs"
    root.mkdir()
    for name in LOGS:
        shutil.copy(SAMPLES / name, root / name)
    (tmp_path / "logscan.toml").write_text(
        f'[scan]\ncache = "{tmp_path / "cache.sqlite"}"\n'
        "recordings = false\nreport = false\nthumbnails = false\n"
        f'[llm]\napi_key_env = "{KEY_ENV}"\n'
    )
    return root


def scan(tree: Path, server: FakeLLMServer, model: str, *extra: str):
    cfg = tree.parent / "logscan.toml"
    args = ["scan", str(tree), "-c", str(cfg), "--out", str(tree.parent / "run"), "--json"]
    args += ["--llm", server.base_url, "--llm-model", model, "--no-cascade", *extra]
    result = runner.invoke(app, args)
    start = result.stdout.find("{")
    summary = json.loads(result.stdout[start:]) if start >= 0 else {}
    return result, summary


def test_scan_against_a_keyless_local_server_judges_every_frame(tree, monkeypatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    with FakeLLMServer(flavour="llamacpp", anomaly_words=("on a billboard",)) as server:
        result, s = scan(tree, server, "smollm2")
        assert all("authorization" not in r.headers for r in server.chat_requests)
    assert result.exit_code == 0, result.output
    assert s["frames"] > 0 and s["llm_undetermined"] == 0 and s["llm_failed"] == 0
    assert s["llm_requests"] == len(server.chat_requests) and s["llm_skipped_by_breaker"] == 0
    meta = json.loads((tree.parent / "run" / "run.json").read_text())
    assert meta["llm"]["mode"]["response_format"] == "json_object_schema"


def test_scan_stops_with_exit_1_when_the_endpoint_refuses(tree, monkeypatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    with FakeLLMServer(flavour="hosted") as server:
        url = server.base_url
        result, s = scan(tree, server, "gpt-4o-mini")
        sent = len(server.chat_requests)
    assert result.exit_code == 1
    lines = [ln for ln in result.stderr.splitlines() if "scan stopped" in ln]
    assert len(lines) == 1 and lines[0].startswith("error: LLM endpoint failed")
    assert "HTTP 401" in lines[0] and url in lines[0] and KEY_ENV in lines[0]
    assert sent == 3 and s["llm_requests"] == 3 and s["llm_failed"] == 3
    assert s["llm_skipped_by_breaker"] > 0 and s["llm_breaker"].startswith(url)
    assert s["logs"] == 2 and "scan stopped after 1 of 2 logs" in s["errors"][0]
    meta = json.loads((tree.parent / "run" / "run.json").read_text())
    assert len(meta["logs"]) == 1 and meta["llm"]["breaker"] == s["llm_breaker"]


def test_keep_going_finishes_with_the_other_detectors(tree, monkeypatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    with FakeLLMServer(flavour="vllm") as server:
        result, s = scan(tree, server, "wrong-model", "--keep-going")
        sent = len(server.chat_requests)
    assert result.exit_code == 0, result.output
    assert sent == 3 and s["llm_undetermined"] == s["frames"] > 0
    assert "not served here" in s["llm_breaker"]
    assert any("LLM not run on the remaining frames" in w for w in s["warnings"])
    frames_per_log = json.loads((tree.parent / "run" / "run.json").read_text())["logs"]
    assert set(frames_per_log) == set(LOGS)


def test_llm_check_prints_the_servers_model_names_as_they_are() -> None:
    """Model names come from the server: markup stays literal, control characters show."""
    import dataclasses

    from fakeserver import FLAVOURS

    odd = "evil[/i]\x1b]0;title\x07"
    flavour = dataclasses.replace(FLAVOURS["llamacpp"], models=("smollm2", odd))
    with FakeLLMServer(flavour=flavour) as server:
        result = runner.invoke(app, ["llm", "check", server.base_url, "--model", "smollm2"])
    assert result.exit_code == 0, result.output
    assert "models    smollm2, evil[/i]\\x1b]0;title\\x07" in result.stdout
    assert "\x1b" not in result.stdout and "\x07" not in result.stdout


def test_llm_budget_finishes_without_the_llm_and_a_rescan_asks_only_the_rest(
    tree, monkeypatch
) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    with FakeLLMServer(flavour="llamacpp", anomaly_words=("on a billboard",), slots=1) as server:
        result, s = scan(tree, server, "smollm2", "--llm-budget", "6")
        first = [str(r.body["messages"]) for r in server.answer_requests]
        assert result.exit_code == 0, result.output
        budget = json.loads((tree.parent / "run" / "run.json").read_text())["llm"]["budget"]
        # 6 requests: the json_schema refusal, then five answers; every other frame has no verdict
        assert s["llm_requests"] == 6 and budget["requests_spent"] == 6
        assert s["llm_not_asked_budget"] == budget["frames_not_asked"] > 0
        assert budget["frames_asked"] + budget["frames_not_asked"] == s["frames"]
        assert s["llm_undetermined"] == 0 and len(budget["not_asked"]) == budget["frames_not_asked"]
        server.reset()
        result, s2 = scan(tree, server, "smollm2", "--llm-budget", "12")
        again = [str(r.body["messages"]) for r in server.answer_requests]
    assert result.exit_code == 0, result.output
    assert s2["llm_cache_hits"] >= 5 and not set(first) & set(again)  # only the rest was asked
    assert s2["llm_not_asked_budget"] < s["llm_not_asked_budget"]
