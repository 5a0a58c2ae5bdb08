"""The HTML report: structure, escaping, CSP, and rendering in headless Chromium."""

from __future__ import annotations

import base64
import hashlib
import json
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
    imgs = [attrs for t, attrs in page.tags if t == "img"]
    n_frames = sum(i.n_frames for i in a.intervals)
    alts = [str(i.get("alt") or "") for i in imgs]
    assert sum(x.startswith("frame at ") for x in alts) == n_frames  # the intervals' frames
    film = [x for x in alts if x.split(" frame at ")[0] in ("normal", "flagged", "unobserved")]
    assert len(film) == len(a.frames)  # the filmstrip: every sampled frame of a short log
    assert sum(x.startswith("flagged frame") for x in film) == sum(r.fused_flag is True for r in a.results)  # fmt: skip
    for src in (str(i.get("src") or "") for i in imgs):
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


# -- templates: escaping by default --------------------------------------------------
TEMPLATES = Path(__file__).resolve().parents[2] / "logscan" / "outputs" / "templates"


def test_report_new_template_field_is_escaped_without_any_filter(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A field added to a template with no escaping call renders hostile text as text."""
    from jinja2 import ChoiceLoader, DictLoader

    from logscan import _templates

    env = _templates.environment()
    probe = '<p id="probe">{% for q in queue %}<span>{{ q.log }}|{{ q.topic }}|{{ q.reasons[0] }}</span>{% endfor %}</p>'
    added = {
        name: (TEMPLATES / name)
        .read_text("utf-8")
        .replace("{% block main %}", "{% block main %}" + probe, 1)
        for name in ("index.html.j2", "log.html.j2")
    }
    monkeypatch.setattr(env, "loader", ChoiceLoader([DictLoader(added), env.loader]))
    env.cache.clear()  # type: ignore[union-attr]
    try:
        rep = build_report(tmp_path / "run")
    finally:
        env.cache.clear()  # type: ignore[union-attr]
    for path in (rep.index, rep.run_dir / log_page_relpath(EVIL_LOG)):
        raw = path.read_text("utf-8")
        page = _Page(raw)
        assert raw.count('id="probe"') == 1, path
        assert page.count("script") == 1, path
        start = raw.index('<p id="probe">')
        probe_page = _Page(raw[start : raw.index("</p>", start) + 4])
        assert {t for t, _ in probe_page.tags} == {"p", "span"}, (
            path
        )  # the hostile text made no tags
        assert "<script>alert(1)" not in raw and "<img src=x" not in raw, path
        text = probe_page.all_text
        assert f"{EVIL_LOG}|/camera/<i>top</i>|{EVIL_LABEL}" in text, path
        assert EVIL_REASON in text, path


def test_templates_let_markup_through_only_by_the_trusted_filter() -> None:
    """No ``|safe``, no autoescape off; every ``|trusted`` is a reviewed use."""
    import re as _re

    from logscan._templates import TRUSTED_USES, environment, trusted, wbr

    assert environment().autoescape is True
    uses = set()
    for path in TEMPLATES.glob("*.j2"):
        src = path.read_text("utf-8")
        assert not _re.search(r"\|\s*safe\b|autoescape\s+false|Markup", src), path.name
        uses |= {(path.name, m) for m in _re.findall(r"\{\{\s*([\w.]+)\s*\|\s*trusted\s*\}\}", src)}
        assert src.count("trusted") == len(_re.findall(r"\|\s*trusted\s*\}\}", src)), path.name
    assert uses == TRUSTED_USES
    # the filters that produce markup escape what they are given
    assert str(wbr("<b>a</b>/c")) == "&lt;b&gt;a&lt;/<wbr>b&gt;/<wbr>c"
    assert str(trusted("<svg></svg>")) == "<svg></svg>"


# -- the review queue -----------------------------------------------------------------
def test_report_index_opens_with_the_queue_and_collapses_the_settings(report: Report) -> None:
    raw = report.index.read_text("utf-8")
    main = raw[raw.index("<main>") :]
    sections = re.findall(r'<section id="(\w+)"', main)
    assert sections[:2] == ["queue", "logs"]  # the queue first, the all-logs table after it
    queue = main[: main.index('<section id="logs"')]
    page = _Page(queue)
    rows = re.findall(r"<tr data-log=.*?</tr>", queue, flags=re.S)
    assert len(rows) == 3
    ids = re.findall(r'data-state="\w+"><td class="num" data-sort="(\d+)">', queue)
    assert [int(i) for i in ids] == [1, 0, 2]
    for row in rows:  # a keyframe thumbnail and a reason in every row
        assert re.search(r'<img src="thumbs/[^"]+\.jpg" alt="keyframe of interval \d+"', row)
        assert re.search(r'<td class="reason">[^<–]{8,}', row)
    imgs = [a["src"] for t, a in page.tags if t == "img"]
    assert all((report.run_dir / str(s)).is_file() for s in imgs)
    judged = main[main.index('<section id="judged">') :]
    judged = judged[: judged.index("</section>")]
    assert judged.startswith('<section id="judged">\n<details>') and "<details open" not in raw
    assert "How this was judged" in judged and "threshold" in judged and "SmolLM2-135M" in judged
    assert "&lt;em&gt;smollm2&lt;/em&gt;" in judged


def test_report_queue_reason_prefers_detector_reasons_then_llm_then_scores(tmp_path: Path) -> None:
    from dataclasses import replace

    from outputs_data import make_scan

    with_llm = make_scan(log="a.mcap")
    no_llm = make_scan(log="b.mcap", first_id=2)
    stored = [
        replace(with_llm.intervals[0], reasons=('"cone" — 0.43 from nearest nominal "pallet"',))
    ]
    stored.append(with_llm.intervals[1])
    results = with_llm.results + [replace(r, verdict=None) for r in no_llm.results]
    plain = [replace(iv, reasons=()) for iv in no_llm.intervals]
    index = write_report(tmp_path, results_frame(results), intervals_frame(stored + plain), {})
    rows = dict(
        re.findall(
            r'data-sort="(\d+)"><a[^>]*>\d+</a></td>.*?<td class="reason">(.*?)</td>',
            index.read_text("utf-8"),
            flags=re.S,
        )
    )
    assert rows["0"].startswith("&#34;cone&#34; — 0.43 from nearest nominal")
    assert rows["1"].startswith("stop sign on a billboard: a stop sign on a billboard is not")
    assert rows["2"].startswith("flagged by knn") and "× threshold" in rows["2"]
    assert "mahalanobis 1.40× threshold" in rows["2"]  # 7.0 / 5.0


def test_report_shows_review_state_and_escapes_notes(tmp_path: Path) -> None:
    from logscan.review import set_verdict

    rep = build_report(tmp_path / "run")
    for df, name in ((results_frame(rep.scans[0].results + rep.scans[1].results), "results"),
                     (intervals_frame(rep.scans[0].intervals + rep.scans[1].intervals), "intervals")):  # fmt: skip
        df.to_parquet(rep.run_dir / f"{name}.parquet")
    set_verdict(rep.run_dir, 2, "accepted", note="<b>benign</b> & fine", by="ann")
    set_verdict(rep.run_dir, 0, "confirmed", by="bob")
    rep = build_report(rep.run_dir)  # a rescan re-renders with today's write_report call
    raw = rep.index.read_text("utf-8")
    states = dict(re.findall(r'data-state="(\w+)"><td class="num" data-sort="(\d+)"', raw))
    assert {v: k for k, v in states.items()} == {"0": "confirmed", "1": "open", "2": "accepted"}
    assert "&lt;b&gt;benign&lt;/b&gt; &amp; fine" in raw and "<b>benign" not in raw
    assert "3 intervals (1 open, 1 accepted, 1 confirmed)" in raw
    evil = (rep.run_dir / log_page_relpath(EVIL_LOG)).read_text("utf-8")
    assert 'class="interval accepted" id="interval-2"' in evil and "accepted by ann" in evil


def test_report_with_unreadable_reviews_says_so(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "reviews.json").write_text("[broken")
    rep = build_report(tmp_path / "run")
    text = _Page(rep.index.read_text("utf-8")).all_text
    assert "cannot read the review verdicts" in text and "every interval is shown as open" in text


@needs_chromium
@pytest.mark.browser
def test_report_queue_filters_by_detector_log_and_state(report: Report, tmp_path: Path) -> None:
    from logscan.review import interval_key

    iv = report.scans[1].intervals[0]  # interval 2, the evil log's
    (report.run_dir / "reviews.json").write_text(json.dumps({"version": 1, "reviews": {
        interval_key(iv.log, iv.topic, iv.start_ns, iv.end_ns): {
            "verdict": "accepted", "by": "ann", "at": "2026-12-16T00:00:00Z", "log": iv.log,
            "topic": iv.topic, "start_ns": iv.start_ns, "end_ns": iv.end_ns, "interval_id": 2}}}))  # fmt: skip
    build_report(report.run_dir)

    def shown(query: str) -> tuple[list[int], str]:
        dom, console = _chromium(report.index.as_uri() + query, tmp_path, "--dump-dom")
        assert console == [], console
        table = dom[dom.index('<section id="queue"') : dom.index('<section id="logs"')]
        assert 'data-filter="ready"' in table, "the filter script did not run"
        rows = re.findall(
            r'<tr data-log="[^"]*" data-detectors="[^"]*" data-state="\w+"( hidden="")?><td class="num" data-sort="(\d+)"',
            table,
        )
        return [int(i) for h, i in rows if not h], table

    dom, _ = _chromium(report.index.as_uri(), tmp_path, "--dump-dom")
    main = dom[dom.index("<main>") :]
    assert re.findall(r'<section id="(\w+)"', main)[:2] == ["queue", "logs"]  # intervals first
    assert 'data-broken-images="0"' in dom  # every keyframe loaded
    for row in re.findall(r"<tr data-log=.*?</tr>", main[: main.index('<section id="logs"')], re.S):
        assert re.search(r'<td class="kf"><img src="thumbs/[^"]+"', row)
        assert re.search(r'<td class="reason">[^<–]{8,}', row)
    judged = main[main.index('<section id="judged">') :]
    assert re.match(r'<section id="judged">\s*<details>\s*<summary>How this was judged', judged)
    ids, table = shown("")
    assert (
        ids == [1, 0, 2]
        and "3 of 3 intervals shown" in table
        and '<div class="filters" id="filters">' in table
    )
    assert shown("?detector=mahalanobis")[0] == [0, 2]  # interval 1 is knn and llm only
    assert shown("?state=accepted")[0] == [2]
    assert shown("?state=open&log=driving%2Frun_a.mcap")[0] == [1, 0]
    ids, table = shown("?detector=mahalanobis&state=open")
    assert ids == [0] and "1 of 3 intervals shown" in table
    assert shown("?detector=no-such-detector")[0] == [1, 0, 2]  # an unknown preset is ignored


@needs_chromium
@pytest.mark.browser
def test_report_queue_is_complete_without_javascript(report: Report, tmp_path: Path) -> None:
    """With the script gone (blocked, not copied), the queue is all there, sorted, filters hidden."""
    (report.run_dir / "report.js").unlink()
    dom, _ = _chromium(report.index.as_uri() + "?detector=mahalanobis", tmp_path, "--dump-dom")
    assert 'data-ok="1"' not in dom  # the script really did not run
    table = dom[dom.index('<section id="queue"') : dom.index('<section id="logs"')]
    assert (
        '<div class="filters" id="filters" hidden="">' in table
    )  # controls that need JS stay hidden
    ids = re.findall(r'data-state="\w+"><td class="num" data-sort="(\d+)">', table)
    assert [int(i) for i in ids] == [1, 0, 2]  # every interval, most anomalous first


def test_report_names_stale_verdicts(tmp_path: Path) -> None:
    from logscan.review import Review, interval_key

    gone = Review(interval_key("driving/run_a.mcap", "/c", 1, 2), "confirmed", "ann",
                  "2026-12-16T00:00:00Z", "driving/run_a.mcap", "/c", 1, 2, 7, "<i>tram</i>")  # fmt: skip
    rep = build_report(tmp_path / "run")
    index = write_report(rep.run_dir, *_tables(rep), {}, reviews={gone.key: gone})
    text = _Page(index.read_text("utf-8")).all_text
    assert "1 verdict in reviews.json names intervals this run no longer has" in text
    assert "confirmed: driving/run_a.mcap /c" in text and "<i>tram</i>" in text


def test_reason_text_folds_whatever_a_detector_stored() -> None:
    from logscan.outputs.report_data import reason_lines, reason_text

    assert reason_text("two\nlines  here") == "two lines here"
    assert reason_text({"text": "elephant on the road", "distance": 0.43}) == "elephant on the road"
    assert reason_text({"distance": 0.43}) == '{"distance": 0.43}'
    iv = {"reasons": '[{"reason": "far from nominal"}, ""]', "peak_t_ns": 0, "detectors": "[]"}
    assert reason_lines(iv, []) == (["far from nominal"], "detectors")
    assert reason_lines({"reasons": "[]", "peak_t_ns": 0, "detectors": '["llm"]'}, []) == (
        [],
        "none",
    )


def _tables(rep: Report) -> tuple[object, object]:
    frames = results_frame(rep.scans[0].results + rep.scans[1].results)
    return frames, intervals_frame(rep.scans[0].intervals + rep.scans[1].intervals)
