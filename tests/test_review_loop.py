"""A reviewer's verdicts teach the next scan, end to end through the CLI (issue 18).

A small tree of sample manipulation logs is scanned with the embedding detector; the
interval flagged on a neutral distractor (a benign tool) is accepted; ``logscan fit
--accepted`` and ``scan --accepted`` take its frames in as nominal data, so the rescan
no longer flags it and changes nothing else; ``--confirm`` verdicts come back as ground
truth from ``logscan eval --reviews``.

The scans compare task colours with the nominal ones only (``colour_terms = []``): with
the basic colour terms the embedding detector no longer flags that neutral distractor,
and this test needs a benign false alarm to accept.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from logscan.cli import app
from logscan.detectors import DetectorBundle

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
# a toy figure the target score (without the basic colour terms) takes for a look-alike
BENIGN = "manip/neutral_distractor_05.mcap"
ANOMALY = "manip/semantic_distractor_01.mcap"
PLAIN = "manip/baseline_01.mcap"
NOMINAL = ("manip_baseline_01.mcap", "manip_baseline_02.mcap", "manip_baseline_03.mcap")

runner = CliRunner()


def _cli(*args: str) -> str:
    res = runner.invoke(app, list(args), catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res.output


def _intervals(run: Path) -> pd.DataFrame:
    return pd.read_parquet(run / "intervals.parquet")


def _spans(run: Path) -> set[tuple[str, str, int, int]]:
    return {
        (str(r["log"]), str(r["topic"]), int(r["start_ns"]), int(r["end_ns"]))
        for r in _intervals(run).to_dict("records")
    }


@pytest.fixture(scope="module")
def loop(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("loop")
    for log in (BENIGN, ANOMALY, PLAIN):
        (tmp / "tree" / log).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SAMPLES / log, tmp / "tree" / log)
    (tmp / "nominal").mkdir()
    for name in NOMINAL:
        shutil.copy(SAMPLES / "nominal" / name, tmp / "nominal" / name)
    cfg = tmp / "logscan.toml"
    cfg.write_text("[detect.embedding]\ncolour_terms = []\n")
    common = ["--detectors", "embedding", "--cache", str(tmp / "cache" / "c.sqlite"), "--json"]
    common += ["--config", str(cfg)]
    paths = {"tmp": tmp, "tree": tmp / "tree", "run1": tmp / "run1", "run2": tmp / "run2"}
    _cli("scan", str(tmp / "tree"), "--nominal", str(tmp / "nominal"), "--out", str(paths["run1"]), *common)  # fmt: skip
    ivs = _intervals(paths["run1"])
    benign = ivs[ivs["log"] == BENIGN]
    assert len(benign) == 1, ivs[["log", "start_ns"]]
    _cli("review", str(paths["run1"]), "--accept", str(int(benign["id"].iloc[0])), "--note", "a toy on the table: benign")  # fmt: skip
    for iv in ivs[ivs["log"] != BENIGN].to_dict("records"):
        _cli("review", str(paths["run1"]), "--confirm", str(int(iv["id"])))
    _cli("scan", str(tmp / "tree"), "--nominal", str(tmp / "nominal"), "--accepted", str(paths["run1"]), "--out", str(paths["run2"]), *common)  # fmt: skip
    return paths


def test_the_sample_scans_intervals_say_why_they_were_flagged(loop: dict[str, Path]) -> None:
    ivs = _intervals(loop["run1"])
    assert len(ivs) >= 2
    for iv in ivs.to_dict("records"):
        reasons = json.loads(iv["reasons"])
        assert reasons, f"interval {iv['id']} of {iv['log']} has no reasons"
        top = reasons[0]
        assert top["detector"] == "embedding" and top["phrase"] and top["nearest"]
        assert f'"{top["phrase"]}"' in top["text"]
    frames = pd.read_parquet(loop["run1"] / "results.parquet")
    flagged = frames[frames["flag_embedding"].fillna(False).astype(bool)]
    assert len(flagged) and (flagged["reasons"] != "[]").all()
    assert (
        frames.loc[~frames["flag_embedding"].fillna(False).astype(bool), "reasons"] == "[]"
    ).all()


def test_an_accepted_interval_is_gone_after_the_rescan_and_nothing_else_changed(
    loop: dict[str, Path],
) -> None:
    before, after = _spans(loop["run1"]), _spans(loop["run2"])
    gone = before - after
    assert {s[0] for s in gone} == {BENIGN} and len(gone) == 1
    assert after == before - gone  # no new interval, every other one where it was
    a = pd.read_parquet(loop["run1"] / "results.parquet").set_index(["log", "topic", "t_ns"])
    b = pd.read_parquet(loop["run2"] / "results.parquet").set_index(["log", "topic", "t_ns"])
    assert a.index.equals(b.index)
    others = a.index.get_level_values("log") != BENIGN
    pd.testing.assert_series_equal(a["flag_fused"][others], b["flag_fused"][others])
    assert not b.loc[BENIGN, "flag_fused"].fillna(False).any()
    # the rescan was fitted with the accepted frames: its bundle's fingerprint says so
    manifest = DetectorBundle.read_manifest(loop["run2"] / "models-accepted" / "manipulation")
    assert manifest["detectors"]["embedding"]["n_nominal"] > 0
    run2 = json.loads((loop["run2"] / "run.json").read_text())
    fp1 = json.loads((loop["run1"] / "run.json").read_text())["detectors"]["embedding"]
    assert (
        run2["detectors"]["embedding"]["manipulation"]["fingerprint"]
        != fp1["manipulation"]["fingerprint"]
    )


def test_fit_with_accepted_writes_bundles_a_scan_can_use(loop: dict[str, Path]) -> None:
    models = loop["tmp"] / "models"
    out = _cli("fit", str(loop["tmp"] / "nominal"), "--out", str(models), "--detectors", "embedding",
               "--accepted", str(loop["run1"]))  # fmt: skip
    assert "accepted intervals added" in out
    plain = loop["tmp"] / "models-plain"
    _cli("fit", str(loop["tmp"] / "nominal"), "--out", str(plain), "--detectors", "embedding")
    with_acc = DetectorBundle.read_manifest(models / "manipulation")
    without = DetectorBundle.read_manifest(plain / "manipulation")
    n_with = with_acc["detectors"]["embedding"]["n_nominal"]
    assert n_with > without["detectors"]["embedding"]["n_nominal"]
    assert with_acc["fingerprint"] != without["fingerprint"]


def test_confirm_verdicts_round_trip_through_eval_reviews(loop: dict[str, Path]) -> None:
    # Logs without labels: the sample logs carry a ground-truth topic, so the scanned tree
    # is moved away; the reviews are then the only ground truth there is.
    moved = loop["tmp"] / "tree-gone"
    shutil.move(loop["tree"], moved)
    try:
        res = runner.invoke(app, ["eval", str(loop["run1"])], catch_exceptions=False)
        assert res.exit_code != 0  # without --reviews there is no ground truth
        out = json.loads(_cli("eval", str(loop["run1"]), "--reviews", "--json"))
    finally:
        shutil.move(moved, loop["tree"])
    gt = out["groundtruth"]
    assert gt["source"].startswith("reviews ")
    matched = gt["matched"]
    assert set(matched) == {BENIGN, ANOMALY}  # baseline_01 has no interval: nothing reviewed
    confirmed = [s for s in _spans(loop["run1"]) if s[0] == ANOMALY]
    assert [tuple(x) for x in matched[ANOMALY]["anomaly_intervals"]] == [
        (s[2], s[3]) for s in confirmed
    ]
    assert matched[BENIGN]["anomaly_intervals"] == []
    # with the labels back, the labelled logs keep their labels (reviews fill only the gaps)
    labelled = json.loads(_cli("eval", str(loop["run1"]), "--reviews", "--json"))
    assert labelled["groundtruth"]["source"].startswith("topic ")


def test_verdicts_reach_the_recording_as_a_merged_review_sidecar(loop: dict[str, Path]) -> None:
    import rerun as rr

    from logscan.outputs.rerun_review import REVIEW_ENTITY, recording_id, review_sidecar

    meta = json.loads((loop["run1"] / "run.json").read_text())
    for log, verdict in ((BENIGN, "accepted"), (ANOMALY, "confirmed")):
        rrd = loop["run1"] / meta["rrd"][log]
        side = review_sidecar(rrd)
        assert side.is_file() and recording_id(side) == recording_id(rrd)  # merged by the viewer
        texts = []
        for chunk in rr.chunk.RrdReader(side).stream():
            if chunk.entity_path == f"/{REVIEW_ENTITY}":
                batch = chunk.to_record_batch()
                col = next(n for n in batch.schema.names if n.endswith("TextLog:text"))
                texts += [v[0] for v in batch.column(col).to_pylist()]
        assert texts and all(f": {verdict} by " in t for t in texts), texts
    iid = int(_intervals(loop["run1"]).query("log == @BENIGN")["id"].iloc[0])
    cmd = _cli("view", str(loop["run1"]), "--interval", str(iid), "--dry-run")
    assert str(review_sidecar(loop["run1"] / meta["rrd"][BENIGN])) in cmd
