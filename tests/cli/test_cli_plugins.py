"""Command plugins: ``logscan.commands`` entry points, a broken one, a missing known one."""

from __future__ import annotations

import sys
import types
from collections.abc import Iterator
from importlib.metadata import EntryPoint

import pytest
import typer
import typer.main
from typer.testing import CliRunner

from logscan.cli import COMMAND_GROUP, KNOWN_PLUGINS, build_app, load_plugins


@pytest.fixture
def plugin_module() -> Iterator[str]:
    """A real importable module holding a ``register(app)`` that adds ``logscan hello``."""
    mod = types.ModuleType("logscan_test_plugin")

    def register(app: typer.Typer) -> None:
        @app.command("hello")
        def hello(name: str) -> None:
            print(f"hello {name}")

    mod.register = register  # type: ignore[attr-defined]
    sys.modules[mod.__name__] = mod
    yield mod.__name__
    del sys.modules[mod.__name__]


def _ep(name: str, value: str) -> EntryPoint:
    return EntryPoint(name=name, value=value, group=COMMAND_GROUP)


def test_plugin_command_is_registered_and_runs(plugin_module: str) -> None:
    app = build_app([_ep("hello", f"{plugin_module}:register")])
    out = CliRunner().invoke(app, ["hello", "robot"])
    assert out.exit_code == 0, out.output
    assert out.output == "hello robot\n"
    assert "hello" in CliRunner().invoke(app, ["--help"]).output


def test_broken_plugin_is_one_warning_line_and_the_rest_loads(
    plugin_module: str, capsys: pytest.CaptureFixture[str]
) -> None:
    target = typer.Typer()
    loaded = load_plugins(
        target,
        [_ep("broken", "no_such_module_xyz:register"), _ep("hello", f"{plugin_module}:register")],
    )
    assert loaded == ["hello"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert (
        "'broken'" in err[0] and "no_such_module_xyz" in err[0] and "ModuleNotFoundError" in err[0]
    )


def test_missing_known_plugin_says_how_to_install_in_one_line() -> None:
    app = build_app([])
    out = CliRunner().invoke(app, ["samples", "somewhere", "--only", "x"])
    assert out.exit_code == 1
    lines = out.output.strip().splitlines()
    assert len(lines) == 1, out.output
    assert "tools/samplegen" in lines[0] and "setup.sh --dev" in lines[0]
    assert set(KNOWN_PLUGINS) == {"samples"}


def test_the_real_app_has_every_core_command() -> None:
    from logscan.cli import COMMANDS, app

    group = typer.main.get_command(app)
    ctx = typer.Context(group)
    names = set(group.list_commands(ctx))  # type: ignore[attr-defined]
    assert set(COMMANDS) <= names and "samples" in names
    for name in COMMANDS:  # each core command's module loads on first use
        assert group.get_command(ctx, name).name == name  # type: ignore[attr-defined]
