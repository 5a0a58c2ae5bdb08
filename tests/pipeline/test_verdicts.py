"""Verdicts teach the next scan by default; one verdict covers a cause (sample logs, embedding only).

Fitted on three short nominal drives, the embedding detector finds the parked car of every
log novel: a false cause that recurs across logs, as ordinary signs do on a long drive.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from browser_util import chromium, needs_chromium
from typer.testing import CliRunner

from logscan.cli import app

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
#: The same billboard stop sign in two logs (one cause), a traffic light on a truck (another).
LOGS = {
    "a/billboard.mcap": "drive/anomalous_stop_sign_01.mcap",
    "b/billboard.mcap": "drive/anomalous_stop_sign_01.mcap",
    "c/truck.mcap": "drive/anomalous_traffic_light_01.mcap",
}
NOMINAL = ("drive_stop_sign_01.mcap", "drive_traffic_light_01.mcap", "drive_stop_sign_03.bag")


def _scan(tree: Path, run: Path, *flags: str) -> dict:
    res = CliRunner().invoke(
        app,
        ["scan", str(tree), "--out", str(run), "--cache", str(tree.parent / "c.sqlite"),
         "--detectors", "embedding", "--json", *flags],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout[res.stdout.index("{") :])


@pytest.fixture(scope="module")
def scanned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    tmp = tmp_path_factory.mktemp("verdicts")
    tree = tmp / "logs"
    for dst, src in LOGS.items():
        (tree / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SAMPLES / src, tree / dst)
    (tree / "nominal").mkdir()
    for name in NOMINAL:
        shutil.copy(SAMPLES / "nominal" / name, tree / "nominal" / name)
    run = tmp / "run"
    return tree, run, _scan(tree, run)


def _causes(run: Path) -> list[dict]:
    res = CliRunner().invoke(app, ["review", str(run), "--causes", "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.mark.slow
def test_one_verdict_per_cause_teaches_the_rescan_and_ignore_verdicts_undoes_it(
    scanned: tuple[Path, Path, dict], tmp_path: Path
) -> None:
    tree, first_run, first = scanned
    run = tmp_path / "run"
    shutil.copytree(first_run, run)
    causes = _causes(run)
    [cost] = first["review_cost"]  # one profile: driving
    assert cost["profile"] == "driving" and first["causes"] == len(causes)
    assert (cost["intervals"], cost["causes"]) == (first["intervals"], len(causes))
    assert cost["intervals_h"] == pytest.approx(cost["intervals"] / cost["hours"])
    assert cost["after_intervals_h"] == cost["intervals_h"]  # no verdict yet
    # fitted on 3 short drives, the parked car of every log is novel: one false cause
    parked = next(c for c in causes if "car parked" in (c["phrase"] or ""))
    assert parked["logs"] == sorted(LOGS) and len(parked["intervals"]) == 3  # across logs
    billboard = next(c for c in causes if "billboard" in (c["phrase"] or ""))
    assert billboard["logs"] == ["a/billboard.mcap", "b/billboard.mcap"]
    assert not set(billboard["intervals"]) & set(parked["intervals"])
    res = CliRunner().invoke(app, ["review", str(run), "--accept-cause", str(parked["number"]),
                                   "--note", "parked cars are ordinary"])  # fmt: skip
    assert res.exit_code == 0, res.output
    reviews = json.loads((run / "reviews.json").read_text())["reviews"]
    assert sorted(reviews) == sorted(parked["intervals"])
    assert {r["verdict"] for r in reviews.values()} == {"accepted"}
    assert {r["note"] for r in reviews.values()} == {"parked cars are ordinary"}

    taught = _scan(tree, run)  # no flag: the run's verdicts are nominal data
    assert taught["describe_computations"] == 0  # the frames' descriptions come from the cache
    assert taught["logs_rescanned"] == len(LOGS) and taught["detector_computations"] > 0
    assert any(
        "3 accepted interval(s) from 1 cause(s) are nominal data" in n for n in taught["notes"]
    )
    after = _causes(run)
    assert not [c for c in after if "car parked" in (c["phrase"] or "")]
    flagged = {log for c in after for log in c["logs"]}
    assert flagged == set(LOGS)  # the billboards and the truck: both anomalies still found
    assert taught["intervals"] == first["intervals"] - 3

    again = _scan(tree, run)  # verdicts unchanged: the bundles are reused, nothing recomputed
    assert again["detector_computations"] == 0 and again["logs_rescanned"] == 0
    assert any("unchanged since the last scan" in n for n in again["notes"])

    ignored = _scan(tree, tmp_path / "ignored", "--ignore-verdicts")
    assert ignored["intervals"] == first["intervals"]
    assert not any("accepted interval" in n for n in ignored["notes"])


@needs_chromium
def test_the_report_shows_cause_cards_with_the_command_and_review_cost(
    scanned: tuple[Path, Path, dict], tmp_path: Path
) -> None:
    _, run, _ = scanned
    dom, console = chromium((run / "index.html").as_uri(), tmp_path, "--dump-dom")
    assert not [c for c in console if "Uncaught" in c]
    assert dom.count('class="cause"') == 2  # the parked car and the billboard; the truck is single
    cards = dom.split('<div class="cause"')[1:]
    assert "--accept-cause 1" in cards[0] and "3 intervals in 3 logs" in cards[0]
    assert cards[0].split("its 3 intervals")[0].count("keyframe of interval") == 3
    assert "2 intervals in 2 logs" in cards[1] and "billboard" in cards[1]
    assert 'id="review-cost"' in dom and 'data-profile="driving"' in dom


@needs_chromium
def test_a_log_page_has_a_filmstrip_with_flagged_and_unobserved_frames_marked_and_closest_calls(
    scanned: tuple[Path, Path, dict], tmp_path: Path
) -> None:
    import pandas as pd

    _, run, _ = scanned
    frames = pd.read_parquet(run / "results.parquet")
    sel = frames[frames["log"] == "c/truck.mcap"]
    page = next((run / "logs").glob("c_truck_mcap-*.html"))
    dom, _ = chromium(page.as_uri(), tmp_path, "--dump-dom")
    strip = dom[dom.index('id="filmstrip"') : dom.index('id="closest"')]
    assert strip.count('<figure class="film') == len(sel)  # a short log: every 2 Hz frame
    assert strip.count('data-state="flagged"') == int((sel["flag_fused"] == True).sum())  # noqa: E712
    assert strip.count('data-state="unobserved"') == int(sel["flag_fused"].isna().sum())
    assert 'data-broken-images="0"' in dom
    closest = dom[dom.index('id="closest"') :]
    unflagged = sel[(sel["flag_fused"] == False) & (sel["score_embedding"] > 0)]  # noqa: E712
    if len(unflagged):
        assert '<table class="closest">' in closest and "embedding" in closest
    else:
        assert "No unflagged frame scored above 0" in closest
