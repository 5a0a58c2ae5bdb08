"""The HTML report: structure, escaping, CSP, and rendering in headless Chromium."""

from __future__ import annotations

import base64
import hashlib
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from browser_util import artifacts_dir, needs_chromium
from browser_util import chromium as _chromium
from outputs_data import EVIL_LABEL, EVIL_LOG, EVIL_REASON, Report, build_report

from logscan.outputs.html import log_page_relpath, write_report
from logscan.outputs.tables import intervals_frame, results_frame


class _Page(HTMLParser):
    """Tags (with attributes), text, and inline script/style bodies of a page."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.raw: dict[str, list[str]] = {"script": [], "style": []}
        self._in: str | None = None
        self.feed(text)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag in self.raw:
            self._in = tag

    def handle_endtag(self, tag: str) -> None:
        self._in = None

    def handle_data(self, data: str) -> None:
        if self._in:
            self.raw[self._in].append(data)
        else:
            self.text.append(data)

    def count(self, tag: str) -> int:
        return sum(1 for t, _ in self.tags if t == tag)

    @property
    def all_text(self) -> str:
        return "".join(self.text)


@pytest.fixture
def report(tmp_path: Path) -> Report:
    return build_report(tmp_path / "run")


def _pages(report: Report) -> dict[str, _Page]:
    paths = [report.index, *sorted((report.run_dir / "logs").glob("*.html"))]
    return {p.name: _Page(p.read_text("utf-8")) for p in paths}


def test_report_writes_index_and_one_page_per_log(report: Report) -> None:
    assert report.index == report.run_dir / "index.html"
    for log in ("driving/run_a.mcap", EVIL_LOG):
        assert (report.run_dir / log_page_relpath(log)).is_file()
    assert len(list((report.run_dir / "logs").glob("*.html"))) == 2
    leftovers = [p for p in report.run_dir.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []


def test_report_index_lists_logs_detectors_and_intervals(report: Report) -> None:
    page = _Page(report.index.read_text("utf-8"))
    text = page.all_text
    assert "driving/run_a.mcap" in text and EVIL_LOG in text
    assert "mahalanobis" in text and "SmolLM2-135M" in text
    assert "treat verdicts as weak evidence" in text
    tables = [a.get("class") or "" for t, a in page.tags if t == "table"]
    assert "sortable intervals" in tables and "sortable logs" in tables
    # 3 intervals, linked to the per-log pages' anchors
    hrefs = [a.get("href") or "" for t, a in page.tags if t == "a"]
    links = [h for h in hrefs if "#interval-" in h]
    assert len(links) == 3
    assert any(h.endswith("#interval-2") for h in links)
    assert ("table", {"id": "eval"}) in page.tags  # trusted extra section kept as markup


def test_report_log_page_has_timeline_thumbnails_and_commands(report: Report) -> None:
    a = report.scans[0]
    page = _Page((report.run_dir / log_page_relpath(a.frames[0].log)).read_text("utf-8"))
    assert page.count("svg") == 1
    # one strip per detector: knn, mahalanobis, llm -> three score polylines
    assert page.count("polyline") == 3
    shaded = [a for t, a in page.tags if t == "rect" and a.get("fill") == "#ffb74d"]
    assert len(shaded) == len(a.intervals)
    imgs = [attrs.get("src") or "" for t, attrs in page.tags if t == "img"]
    n_frames = sum(i.n_frames for i in a.intervals)
    assert len(imgs) == n_frames
    for src in imgs:
        assert src.startswith("../thumbs/")
        assert (report.run_dir / "logs" / src).resolve().is_file()
    text = page.all_text
    assert f"logscan view {report.run_dir} --interval 0" in text
    assert f"rerun {report.run_dir / 'recordings/run_a.rrd'}" in text
    assert "2023-11-14T22:13:23.000Z" in text  # interval 0 starts 3 s after T0
    assert "a stop sign on a billboard is not a traffic control" in text


def test_report_escapes_text_from_logs_and_models(report: Report) -> None:
    for name, page in _pages(report).items():
        assert page.count("script") == 1, name  # ours only
        assert page.count("em") == 0 and page.count("i") == 0, name
        for tag, attrs in page.tags:
            assert not any(k.startswith("on") for k in attrs), (name, tag, attrs)
            if tag == "img":
                assert attrs.get("src") != "x", name
    evil = _Page((report.run_dir / log_page_relpath(EVIL_LOG)).read_text("utf-8"))
    text = evil.all_text
    assert EVIL_LOG in text and EVIL_LABEL in text and EVIL_REASON in text
    assert "/camera/<i>top</i>" in text
    raw = (report.run_dir / log_page_relpath(EVIL_LOG)).read_text("utf-8")
    assert "<script>alert(1)" not in raw and "<img src=x" not in raw


def test_report_csp_allows_exactly_its_own_assets(report: Report) -> None:
    """The stylesheet is inline and allowed by its hash; the only script is report.js beside the pages."""
    for name, page in _pages(report).items():
        csp = next(a["content"] for t, a in page.tags if t == "meta" and a.get("http-equiv"))
        assert csp is not None and "default-src 'none'" in csp and "unsafe-inline" not in csp
        (body,) = page.raw["style"]
        digest = base64.b64encode(hashlib.sha256(body.encode()).digest()).decode()
        assert f"style-src 'sha256-{digest}'" in csp, name
        assert "script-src 'self';" in csp, name
        assert page.raw["script"] == [], name  # no inline script at all
        (src,) = [a.get("src") for t, a in page.tags if t == "script"]
        base = report.run_dir if name == "index.html" else report.run_dir / "logs"
        assert src is not None and (base / src).resolve() == report.run_dir / "report.js", name
        assert not [a for t, a in page.tags if "style" in a], name  # no style= attributes
    assert "innerHTML" not in (report.run_dir / "report.js").read_text("utf-8")


def test_report_without_frames_or_intervals(tmp_path: Path) -> None:
    index = write_report(tmp_path, results_frame([]), intervals_frame([]), {})
    text = _Page(index.read_text("utf-8")).all_text
    assert "No logs were scanned." in text and "No intervals were flagged." in text


def test_report_without_thumbnails_says_so(tmp_path: Path) -> None:
    rep = build_report(tmp_path / "run", thumbs=False)
    page = _Page((rep.run_dir / log_page_relpath("driving/run_a.mcap")).read_text("utf-8"))
    assert page.count("img") == 0 and "no thumbnail" in page.all_text


# -- headless Chromium ------------------------------------------------------------------
@needs_chromium
@pytest.mark.browser
@pytest.mark.slow
def test_report_renders_in_chromium_without_console_errors(report: Report, tmp_path: Path) -> None:
    for page in (report.index, report.run_dir / log_page_relpath("driving/run_a.mcap")):
        dom, console = _chromium(page.as_uri(), tmp_path, "--dump-dom")
        assert console == [], console
        assert 'data-ok="1"' in dom, "the report's script did not run"
        assert 'data-broken-images="0"' in dom, "a thumbnail did not load"
        assert 'data-sortable="ready"' in dom
    out = artifacts_dir(tmp_path)
    for name, page in (("report-index.png", report.index),
                       ("report-log.png", report.run_dir / log_page_relpath("driving/run_a.mcap"))):  # fmt: skip
        _, console = _chromium(page.as_uri(), tmp_path, f"--screenshot={out / name}")
        assert console == []
        assert (out / name).stat().st_size > 10_000


@needs_chromium
@pytest.mark.browser
def test_report_intervals_table_is_sorted_by_script(report: Report, tmp_path: Path) -> None:
    dom, console = _chromium(report.index.as_uri(), tmp_path, "--dump-dom")
    assert console == []
    table = dom[dom.index('class="sortable intervals"') :]
    table = table[: table.index("</table>")]
    ids = [int(m) for m in re.findall(r'<tr[^>]*><td class="num" data-sort="(\d+)">', table)]
    # written in id order (0, 1, 2); the script sorts by peak, highest first: 3.5, 3.0, 2.5
    assert ids == [1, 0, 2]
    assert 'aria-sort="descending"' in table


@needs_chromium
@pytest.mark.browser
def test_report_markup_from_logs_stays_text_in_browser(report: Report, tmp_path: Path) -> None:
    dom, console = _chromium(
        (report.run_dir / log_page_relpath(EVIL_LOG)).as_uri(), tmp_path, "--dump-dom"
    )
    assert console == []  # alert() would not log, but a blocked/injected script would
    page = _Page(dom)
    assert page.count("script") == 1
    assert page.count("i") == 0 and not [
        a for t, a in page.tags if t == "img" and a.get("src") == "x"
    ]
    assert EVIL_LABEL in page.all_text and EVIL_REASON in page.all_text


def test_report_tolerates_partial_tables(tmp_path: Path) -> None:
    """Intervals whose frames are missing, frames without any detector column, a single frame."""
    from logscan.records import FrameResult, Interval

    frames = results_frame([FrameResult("solo.mcap", "/c", 5, "d", None)])
    orphan = Interval(0, "gone.bag", "/c", 10, 20, 2, ("knn",), 15, float("nan"))
    index = write_report(
        tmp_path, frames, intervals_frame([orphan]), {"rrd": {"solo.mcap": "r.rrd"}}
    )
    text = _Page(index.read_text("utf-8")).all_text
    assert "solo.mcap" in text and "gone.bag" in text
    solo = _Page((tmp_path / log_page_relpath("solo.mcap")).read_text("utf-8"))
    assert solo.count("svg") == 1 and solo.count("polyline") == 0
    gone = _Page((tmp_path / log_page_relpath("gone.bag")).read_text("utf-8")).all_text
    assert "Interval 0" in gone and "No frames." in gone
