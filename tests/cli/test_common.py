"""One-line messages of the CLI: untrusted text (topic names, causes, LLM output) printed
literally, once escaped, on one line."""

from __future__ import annotations

import pytest

from logscan.cli import _common


@pytest.mark.parametrize("say, label", [(_common.warn, "warning"), (_common.note, "note")])
def test_a_message_with_markup_characters_prints_literally_on_one_line(
    say, label: str, capsys: pytest.CaptureFixture[str]
) -> None:
    say("topic [/cam/front] [bold]unread[/bold]:\n  no decoder")
    err = capsys.readouterr().err
    assert err == f"{label}: topic [/cam/front] [bold]unread[/bold]: no decoder\n"
    assert "\\[" not in err  # escaped once, not twice


def test_emoji_codes_and_markup_print_as_they_are(capsys: pytest.CaptureFixture[str]) -> None:
    _common.say("/cam/:smile:/[bold]x[/bold] [/i]")
    _common.warn("topic /a:thumbs_up: unread")
    out, err = capsys.readouterr()
    assert out == "/cam/:smile:/[bold]x[/bold] [/i]\n"
    assert err == "warning: topic /a:thumbs_up: unread\n"


def test_control_characters_print_as_escapes_never_as_themselves(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """An ESC in a topic name would reach the terminal as a sequence (rich passes it)."""
    _common.say("/cam\x1b]0;owned\x07/image\x9b2J")
    _common.warn("topic /a\x1b[31m\x00: unread")
    out, err = capsys.readouterr()
    assert out == "/cam\\x1b]0;owned\\x07/image\\x9b2J\n"
    assert err == "warning: topic /a\\x1b[31m\\x00: unread\n"
    assert _common.literal("[bold]\x1b") == "\\[bold]\\x1b"
