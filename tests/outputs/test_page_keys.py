"""Report pages keyed by their inputs: an unchanged log's page is not rendered again."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from outputs_data import build_report, make_scan

from logscan.outputs.html import write_report
from logscan.outputs.page_keys import is_current, page_key, stored_key, write_keyed
from logscan.outputs.report_data import log_page_relpath
from logscan.outputs.tables import intervals_frame, results_frame


def test_key_follows_every_cell_column_and_value() -> None:
    df = results_frame(make_scan(n=4).results)
    key = page_key("log", df, {"a": 1})
    assert page_key("log", df.copy(), {"a": 1}) == key  # equal inputs, equal key
    changed = df.copy()
    changed.loc[2, "description"] = "a car on a billboard"
    assert page_key("log", changed, {"a": 1}) != key
    assert page_key("log", df.rename(columns={"topic": "t"}), {"a": 1}) != key
    assert page_key("log", df, {"a": 2}) != key
    assert page_key("other", df, {"a": 1}) != key
    assert page_key("log", df.iloc[0:0], {"a": 1}) != key


def test_key_is_written_into_the_page_and_read_back(tmp_path: Path) -> None:
    page = tmp_path / "p.html"
    assert stored_key(page) is None and not is_current(page, "0" * 64)
    key = page_key("x")
    write_keyed(page, "<!doctype html>\n<html></html>", key)
    assert page.read_text().startswith("<!doctype html>")
    assert stored_key(page) == key and is_current(page, key)
    assert not is_current(page, page_key("y"))
    page.write_text(page.read_text()[:-20])  # truncated: no key, so rendered again
    assert stored_key(page) is None


@pytest.mark.parametrize("tail", ["<!-- logscan page key nothex -->\n", "no comment at all\n"])
def test_a_garbled_key_is_no_key(tmp_path: Path, tail: str) -> None:
    page = tmp_path / "p.html"
    page.write_text("<html></html>\n" + tail)
    assert stored_key(page) is None


def _mtimes(run: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (run / "logs").glob("*.html")}


def test_report_rewrites_only_the_pages_whose_inputs_changed(tmp_path: Path) -> None:
    report = build_report(tmp_path)
    a, b = report.scans
    frames = results_frame(a.results + b.results)
    intervals = intervals_frame(a.intervals + b.intervals)
    meta = {"created": "2026-12-13T13:00:00Z", "root": "sample_logs"}
    write_report(tmp_path, frames, intervals, meta)
    first = _mtimes(tmp_path)
    for p in (tmp_path / "logs").glob("*.html"):  # an old mtime shows any rewrite
        os.utime(p, ns=(1_000_000_000, 1_000_000_000))
    old = _mtimes(tmp_path)
    write_report(tmp_path, frames, intervals, {**meta, "created": "2026-12-14T09:00:00Z"})
    assert _mtimes(tmp_path) == old  # nothing a log page shows changed
    a_page = log_page_relpath(a.results[0].log).split("/")[-1]
    changed = frames.copy()
    row = changed.index[changed["log"] == a.results[0].log][3]
    changed.loc[row, "description"] = "a cow on the road"
    write_report(tmp_path, changed, intervals, meta)
    now = _mtimes(tmp_path)
    assert now[a_page] != old[a_page]  # a's page is rendered again ...
    others = {k: v for k, v in now.items() if k != a_page}
    assert others == {k: v for k, v in old.items() if k != a_page}  # ... and only it
    assert set(first) == set(now)


def test_a_page_with_another_key_is_rendered_again(tmp_path: Path) -> None:
    build_report(tmp_path)
    a = make_scan()
    page = tmp_path / log_page_relpath(a.results[0].log)
    text = page.read_text()
    page.write_text(text.replace(stored_key(page) or "", "f" * 64))  # rendered by other code
    frames = results_frame(a.results)
    write_report(tmp_path, frames, intervals_frame(a.intervals), {})
    assert stored_key(page) != "f" * 64


def test_index_of_an_unchanged_run_gets_only_its_time_replaced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import logscan.outputs.html as html

    a = make_scan()
    frames, intervals = results_frame(a.results), intervals_frame(a.intervals)
    meta = {"created": "2026-12-13T13:00:00Z", "summary": {"wall_s": 1.0}}
    write_report(tmp_path, frames, intervals, meta)
    first = (tmp_path / "index.html").read_text()
    rendered: list[int] = []
    real = html._index
    monkeypatch.setattr(html, "_index", lambda *a, **k: rendered.append(1) or real(*a, **k))
    later = {"created": "2026-12-14T09:30:00Z", "summary": {"wall_s": 2.5}}
    write_report(tmp_path, frames, intervals, later)
    assert rendered == []  # the same run but for its time and duration: not rendered again
    text = (tmp_path / "index.html").read_text()
    assert '<span class="created">2026-12-14T09:30:00Z</span>' in text
    assert text.replace("2026-12-14T09:30:00Z", "2026-12-13T13:00:00Z") == first
    write_report(tmp_path, frames, intervals, {**later, "title": "<b>fleet</b> A"})
    assert rendered == [1]  # anything else the index shows renders it again
    assert "&lt;b&gt;fleet&lt;/b&gt; A" in (tmp_path / "index.html").read_text()
