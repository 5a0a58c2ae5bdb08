"""eval.json round trip, the HTML fragment (escaped, inline SVG) and the terminal tables."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import numpy as np
from eval_helpers import STEP, concat, steps
from rich.console import Console

from logscan.evaluate import (
    EvalResult,
    GroundTruth,
    LogTruth,
    evaluate,
    render_eval_html,
    render_eval_page,
    result_from_json,
    rich_tables,
)
from logscan.evaluate.render import roc_svg


def _result(detector: str = "scod") -> EvalResult:
    t = np.arange(6, dtype=np.int64) * STEP
    sc = np.array([0.1, 0.9, 0.6, 0.2, 0.4, 0.7])
    m = np.array([0.9, 0.2, 0.3, 0.1, 0.1, 0.2])
    results = concat(
        steps(
            "d/anomalous_stop_sign_01.mcap",
            t,
            {detector: sc > 0.5, "fused": sc > 0.5},
            {detector: sc},
        ),
        steps(
            "d/nominal_stop_sign_01.mcap",
            t,
            {detector: sc > 0.8, "fused": sc > 0.8},
            {detector: sc},
        ),
        steps(
            "m/semantic_distractor_01.mcap", t, {detector: m > 0.5, "fused": m > 0.5}, {detector: m}
        ),
        steps(
            "m/neutral_distractor_01.mcap", t, {detector: m < 0, "fused": m < 0}, {detector: m / 2}
        ),
    )
    logs = {
        "d/anomalous_stop_sign_01.mcap": LogTruth(
            "d/anomalous_stop_sign_01.mcap", "driving", "anomalous_stop_sign", ((STEP, 2 * STEP),)
        ),
        "d/nominal_stop_sign_01.mcap": LogTruth(
            "d/nominal_stop_sign_01.mcap", "driving", "nominal_stop_sign"
        ),
        "m/semantic_distractor_01.mcap": LogTruth(
            "m/semantic_distractor_01.mcap",
            "manipulation",
            "semantic_distractor",
            (),
            False,
            "spatula",
        ),
        "m/neutral_distractor_01.mcap": LogTruth(
            "m/neutral_distractor_01.mcap", "manipulation", "neutral_distractor", (), True, None
        ),
        "d/never_scanned.mcap": LogTruth("d/never_scanned.mcap", "driving", "strange_object"),
    }
    return evaluate(results, GroundTruth(logs, "gt.json"), run="runs/x")


def test_result_from_json_round_trips_eval_json() -> None:
    res = _result()
    data = json.loads(json.dumps(res.to_json(), allow_nan=False))
    back = result_from_json(data)
    assert back.to_json() == data
    assert render_eval_html(back) == render_eval_html(res)


def test_eval_json_schema_has_every_table() -> None:
    data = _result().to_json()
    assert data["version"] == 1 and data["detectors"] == ["scod", "fused"]
    assert data["groundtruth"]["missing_from_results"] == ["d/never_scanned.mcap"]
    total = data["driving"]["detectors"]["scod"]["total"]
    assert {
        "anomalies",
        "nominal",
        "tp",
        "fn",
        "unobserved",
        "tn",
        "fp",
        "tpr",
        "fnr",
        "tnr",
        "fpr",
    } <= set(total)
    # outside the interval: 0.7 in the anomalous log and 0.9 in the nominal one are flagged
    assert (total["tp"], total["fn"], total["fp"], total["tn"]) == (1, 0, 2, 8)
    assert data["driving"]["detectors"]["scod"]["nominal_traffic_light"]["tnr"] is None
    sem = data["manipulation"]["detectors"]["scod"]["semantic_distractor"]
    assert sem == {
        "episodes": 1,
        "detected": 1,
        "rate": 1.0,
        "confusion": {"failure": {"detected": 1, "missed": 0}},
    }
    curves = {(c["detector"], c["domain"]) for c in data["threshold_free"]}
    assert curves == {("scod", "driving"), ("scod", "manipulation")}  # fused has no score
    assert data["summary"]["driving"]["best"] in {"scod", "fused"}


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.attrs: list[tuple[str, str | None]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        self.attrs += attrs


def test_render_eval_html_escapes_names_and_embeds_svg_only() -> None:
    res = _result("<script>alert(1)</script>")
    frag = render_eval_html(res)
    assert "<script>" not in frag and "&lt;script&gt;" in frag
    # the report's CSP allows only its own hashed stylesheet: no inline styles in the fragment
    assert "style=" not in frag and "<style" not in frag
    p = _Collect()
    p.feed(render_eval_page(res))
    assert "script" not in p.tags and "svg" in p.tags and "table" in p.tags and "style" in p.tags
    assert not [a for a, _ in p.attrs if a in ("src", "href")]  # no external assets


def test_roc_svg_marks_the_operating_point() -> None:
    res = _result()
    curve = next(c for c in res.curves if c.domain == "driving")
    svg = roc_svg(curve, size=220)
    # TPR 1.0 and FPR 2/10 at threshold 0.5: x = 30 + 0.2 * 160, y = 30 + 0 * 160
    assert curve.op_fpr == 0.2 and curve.op_tpr == 1.0
    m = re.search(r'<circle class="op" cx="([\d.]+)" cy="([\d.]+)"', svg)
    assert m is not None and (float(m.group(1)), float(m.group(2))) == (62.0, 30.0)
    assert svg.count("<polyline") == 1 and "AUROC" in svg


def test_rich_tables_render_paper_layout() -> None:
    console = Console(width=220, record=True)
    for table in rich_tables(_result()):
        console.print(table)
    text = console.export_text()
    for needle in ("anomalies", "nominal obs", "TPR", "FPR", "N/A", "Table 5",
                   "Table 6", "failure", "detected", "AUROC", "Semantic distractor"):  # fmt: skip
        assert needle in text, needle


def test_rich_tables_print_names_with_markup_characters_as_they_are() -> None:
    """A detector (a plugin's) named with brackets: shown, not taken as rich markup."""
    name = "sc[night]od[/i]"
    console = Console(width=260, record=True)
    for table in rich_tables(_result(name)):
        console.print(table)  # a stray closing tag raised MarkupError
    text = console.export_text()
    assert f"{name} TPR" in text and text.count(name) >= 4  # tables 1/3, 5, 6 and AUROC
