"""``logscan eval`` on run directories written with the real results writer."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from logscan.cli import app
from logscan.outputs.tables import intervals_frame, results_frame, write_parquet
from logscan.records import DetectorScore, FrameResult

S = 1_000_000_000
T0 = 1_700_000_000 * S
CAM = "/camera/front/image/compressed"
runner = CliRunner()

# log -> (scenario, anomaly interval in steps or None, steps flagged by mahalanobis, steps the LLM flags)
LOGS = {
    "drive/nominal_stop_sign_01.mcap": ("nominal_stop_sign", None, {3}, set()),
    "drive/anomalous_stop_sign_01.mcap": ("anomalous_stop_sign", (2, 4), {7}, {3}),
    "drive/strange_object_02": ("strange_object", (0, 0), set(), {0, 9}),
}


def _results(n: int = 10) -> list[FrameResult]:
    out = []
    for log, (_, _, maha, llm) in LOGS.items():
        for i in range(n):
            t = T0 + i * S // 2
            scores = (
                DetectorScore("mahalanobis", 2.0 if i in maha else 0.5 + i / 100, 1.0, i in maha),
                DetectorScore("llm", 0.9 if i in llm else 0.1, 0.5, i in llm),
            )
            out.append(
                FrameResult(log, CAM, t, f"{log}{i}", None, scores, None, bool(i in maha | llm))
            )
    return out


def _groundtruth() -> dict[str, object]:
    logs = {}
    for log, (scenario, iv, _, _) in LOGS.items():
        ivs = [] if iv is None else [[T0 + iv[0] * S // 2, T0 + iv[1] * S // 2]]
        logs[log] = {"domain": "driving", "scenario": scenario, "anomaly_intervals": ivs,
                     "success": None, "distractor": None}  # fmt: skip
    return {"version": 1, "logs": logs}


def _run_dir(tmp_path: Path, sidecar: bool = True) -> Path:
    root, run = tmp_path / "logs", tmp_path / "run"
    root.mkdir()
    run.mkdir()
    if sidecar:
        (root / "groundtruth.json").write_text(json.dumps(_groundtruth()))
    write_parquet(results_frame(_results()), run / "results.parquet")
    write_parquet(intervals_frame([]), run / "intervals.parquet")
    (run / "run.json").write_text(json.dumps({"root": str(root)}))
    return run


def test_eval_command_prints_tables_and_writes_outputs(tmp_path: Path) -> None:
    run = _run_dir(tmp_path)
    res = runner.invoke(app, ["eval", str(run)])
    assert res.exit_code == 0, res.output
    assert "TPR" in res.output and "mahalanobis" in res.output and "AUROC" in res.output
    data = json.loads((run / "eval.json").read_text())
    llm = data["driving"]["detectors"]["llm"]
    # llm: TP in both anomalous logs (steps 3 and 0); FP only at strange_object step 9
    assert (llm["total"]["tp"], llm["total"]["fn"], llm["total"]["fp"], llm["total"]["tn"]) == (
        2,
        0,
        1,
        25,
    )
    maha = data["driving"]["detectors"]["mahalanobis"]["total"]
    assert (maha["tp"], maha["fn"], maha["fp"], maha["tn"]) == (0, 2, 2, 24)
    assert data["summary"]["driving"]["best"] == "llm"
    assert data["detectors"] == ["llm", "mahalanobis", "fused"]
    page = (run / "eval.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "<svg" in page
    assert "wrote" in res.output


def test_eval_command_json_matches_eval_json(tmp_path: Path) -> None:
    run = _run_dir(tmp_path)
    res = runner.invoke(app, ["eval", str(run), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout) == json.loads((run / "eval.json").read_text())


def test_eval_command_groundtruth_csv_option(tmp_path: Path) -> None:
    run = _run_dir(tmp_path, sidecar=False)
    rows = ["log,domain,scenario,start_ns,end_ns,success"]
    for log, entry in _groundtruth()["logs"].items():  # type: ignore[attr-defined]
        ivs = entry["anomaly_intervals"] or [["", ""]]
        rows += [f"{log},driving,{entry['scenario']},{a},{b}," for a, b in ivs]
    csv = tmp_path / "gt.csv"
    csv.write_text("\n".join(rows) + "\n")
    res = runner.invoke(app, ["eval", str(run), "--groundtruth", str(csv), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["groundtruth"]["source"] == str(csv)
    assert data["driving"]["detectors"]["llm"]["total"]["tp"] == 2


def test_eval_command_exclude_drops_logs_from_results_and_truth(tmp_path: Path) -> None:
    run = _run_dir(tmp_path)
    res = runner.invoke(app, ["eval", str(run), "--json", "--exclude", "strange_*"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert sorted(data["groundtruth"]["matched"]) == [
        "drive/anomalous_stop_sign_01.mcap",
        "drive/nominal_stop_sign_01.mcap",
    ]
    assert data["groundtruth"]["missing_from_results"] == []
    assert data["driving"]["groundtruth"]["total"]["anomalies"] == 1


def test_eval_command_errors_in_one_line(tmp_path: Path) -> None:
    run = _run_dir(tmp_path, sidecar=False)
    (run / "run.json").write_text(json.dumps({"root": str(tmp_path / "gone")}))
    res = runner.invoke(app, ["eval", str(run)])
    assert res.exit_code == 2  # a usage error: the command needs --groundtruth
    assert "scanned root is gone" in res.output and len(res.output.strip().splitlines()) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["eval", str(empty)])
    assert res.exit_code == 2 and "no results.parquet" in res.output  # not a run directory


def _write_gt_mcap(path: Path, in_view: list[bool]) -> None:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        schema = w.register_msgdef("std_msgs/msg/String", "string data")
        for i, v in enumerate(in_view):
            t = T0 + i * S // 2
            text = json.dumps({"in_view": v, "kind": "stop_sign_billboard" if v else None})
            w.write_message(
                "/groundtruth/anomaly", schema, {"data": text}, log_time=t, publish_time=t
            )
        w.finish()


def test_eval_command_reads_groundtruth_topic(tmp_path: Path) -> None:
    run = _run_dir(tmp_path, sidecar=False)
    root = tmp_path / "logs"
    (root / "drive").mkdir()
    _write_gt_mcap(root / "drive/nominal_stop_sign_01.mcap", [False] * 10)
    _write_gt_mcap(root / "drive/anomalous_stop_sign_01.mcap", [i in (2, 3, 4) for i in range(10)])
    # strange_object_02 has no log file here: it is warned about and left without truth
    res = runner.invoke(app, ["eval", str(run), "--json"])
    assert res.exit_code == 0, res.output
    assert "strange_object_02" in res.stderr
    data = json.loads(res.stdout)
    assert data["groundtruth"]["unmatched_results_logs"] == ["drive/strange_object_02"]
    assert data["groundtruth"]["source"] == "topic /groundtruth/anomaly"
    anom = data["groundtruth"]["matched"]["drive/anomalous_stop_sign_01.mcap"]
    assert anom["scenario"] == "anomalous_stop_sign"
    assert anom["anomaly_intervals"] == [[T0 + S, T0 + 2 * S]]
    assert data["driving"]["detectors"]["llm"]["anomalous_stop_sign"]["tp"] == 1


@pytest.mark.parametrize("flag", ["--help"])
def test_eval_command_help_lists_options(flag: str) -> None:
    res = runner.invoke(app, ["eval", flag])
    assert res.exit_code == 0 and "--groundtruth" in res.output and "--json" in res.output


def test_truth_from_logs_reads_json_encoded_mcap(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from logscan.cli.eval import truth_from_logs

    path = tmp_path / "strange_object_07.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="logscan-tests")
        schema = w.register_schema("GroundTruth", "jsonschema", b'{"type": "object"}')
        chan = w.register_channel("/groundtruth/anomaly", "json", schema)
        for i in range(6):
            t = T0 + i * S // 2
            doc = {
                "stamp_ns": t,
                "in_view": 1 <= i <= 3,
                "kind": "elephant" if 1 <= i <= 3 else None,
            }
            w.add_message(chan, t, json.dumps(doc).encode(), t)
        w.finish()
    truth = truth_from_logs(tmp_path, ["strange_object_07.mcap"])
    lt = truth.logs["strange_object_07.mcap"]
    assert (lt.domain, lt.scenario) == ("driving", "strange_object")
    assert lt.anomaly_intervals == ((T0 + S // 2, T0 + 3 * S // 2),)
