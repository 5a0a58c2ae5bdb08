"""The frame index the scan writes: one row per sampled frame, kept in step with the run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from search_tree import NOMINAL_LOGS, SAMPLES, SCENARIO, make_tree, scan

from logscan.search.schema import IMAGE_DIM, TEXT_DIM, indexed_logs, read_manifest
from logscan.search.store import FrameIndex


def _rows(run: Path) -> pd.DataFrame:
    idx = FrameIndex.open(run)
    return idx.table.search().limit(None).to_arrow().to_pandas()


def test_the_index_holds_every_sampled_frame_with_both_vectors(scanned: Path) -> None:
    rows = _rows(scanned)
    results = pd.read_parquet(scanned / "results.parquet")
    assert len(rows) == len(results)
    key = ["log", "topic", "t_ns"]
    merged = rows.merge(results, on=key, suffixes=("", "_run"))
    assert len(merged) == len(results)
    assert (merged["digest"] == merged["digest_run"]).all()
    assert (merged["flagged"] == (merged["flag_fused"] == True)).all()  # noqa: E712
    assert (merged["thumb"] == merged["thumb_run"]).all()
    text = np.stack(rows["text_vec"].to_numpy())
    image = np.stack(rows["image_vec"].to_numpy())
    assert text.shape == (len(rows), TEXT_DIM) and image.shape == (len(rows), IMAGE_DIM)
    observed = rows["observed"].to_numpy()
    assert np.allclose(np.linalg.norm(text[observed], axis=1), 1, atol=1e-4)
    assert not text[~observed].any()  # unobserved: no description, no text vector
    assert rows["has_image"].all() and np.allclose(np.linalg.norm(image, axis=1), 1, atol=1e-4)
    ivs = pd.read_parquet(scanned / "intervals.parquet")
    inside = rows[rows["interval"] >= 0]
    assert set(inside["interval"]) <= set(ivs["id"]) and (inside["interval_key"] != "").all()
    assert set(rows["profile"]) == {"driving"}
    doc = read_manifest(scanned)
    assert doc is not None and set(doc["logs"]) == set(SCENARIO + NOMINAL_LOGS)
    assert doc["image"]["backbone"] == "efficientnet-lite0" and doc["text"]["dim"] == TEXT_DIM


def test_the_image_vectors_are_the_backbones_features_of_the_frames(scanned: Path) -> None:
    """What the scan handed over is EfficientNet-Lite0's pooled vector of each frame."""
    from logscan.detectors.features import shared_extractor
    from logscan.logs import open_log, sample_frames
    from logscan.models import prepare_image

    log = SCENARIO[0]
    with open_log(SAMPLES / log) as lg:
        topic = lg.info.topics_with_role("camera")[0].name
        frames = [f for _, f in zip(range(3), sample_frames(lg, topic), strict=False)]
    want = shared_extractor().extract([prepare_image(f.image) for f in frames]).pooled
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    rows = _rows(scanned).set_index(["log", "topic", "t_ns"])
    got = np.stack([rows.loc[(log, topic, f.t_ns), "image_vec"] for f in frames])
    assert np.allclose(got, want, atol=2e-3)  # float16 in the cache


@pytest.mark.slow
def test_a_rescan_appends_the_new_logs_drops_the_removed_and_keeps_the_rest(tmp_path: Path) -> None:
    keep, gone = NOMINAL_LOGS[0], SCENARIO[0]
    tree = make_tree(tmp_path / "logs", (keep, gone))
    run, cache = tmp_path / "run", tmp_path / "c.sqlite"
    scan(tree, run, cache)
    first = _rows(run)
    assert set(first["log"]) == {keep, gone}
    before = indexed_logs(run)

    (tree / gone).unlink()
    shutil.copy(SAMPLES / SCENARIO[1], tree / SCENARIO[1])
    summary = scan(tree, run, cache)
    assert summary["logs_reused"] == 1 and summary["logs_removed"] == 1
    after = _rows(run)
    assert set(after["log"]) == {keep, SCENARIO[1]}
    assert indexed_logs(run)[keep] == before[keep]
    kept = lambda df: df[df["log"] == keep].sort_values("t_ns").reset_index(drop=True)  # noqa: E731
    pd.testing.assert_frame_equal(kept(first), kept(after))
    results = pd.read_parquet(run / "results.parquet")
    assert len(after) == len(results)

    shutil.rmtree(run / "index")  # an index lost (or a run scanned before it had one)
    rebuilt = scan(tree, run, cache)
    assert rebuilt["logs_reused"] == 0 and rebuilt["describe_computations"] == 0
    assert any("not in the run's frame index: read again to add it" in n for n in rebuilt["notes"])
    again = _rows(run)
    assert len(again) == len(results) and set(again["log"]) == {keep, SCENARIO[1]}
    assert scan(tree, run, cache)["logs_reused"] == 2  # and then it is reused as before


@pytest.mark.slow
def test_the_index_takes_the_features_the_image_detectors_computed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With an image detector on the same backbone, no frame goes through it twice."""
    from typer.testing import CliRunner

    from logscan.cli import app
    from logscan.detectors.features import FeatureExtractor

    tree = make_tree(tmp_path / "logs", (SCENARIO[0],))
    real = FeatureExtractor.extract
    seen: list[int] = []

    def counting(self: FeatureExtractor, images: object) -> object:
        seen.append(len(images))  # type: ignore[arg-type]
        return real(self, images)  # type: ignore[arg-type]

    monkeypatch.setattr(FeatureExtractor, "extract", counting)
    passes = {}
    for index in ("true", "false"):
        cfg = tmp_path / f"{index}.toml"
        cfg.write_text(f"[scan]\nindex = {index}\n")
        seen.clear()
        res = CliRunner().invoke(app, ["scan", str(tree), "--out", str(tmp_path / index), "--config", str(cfg),
                                       "--cache", str(tmp_path / f"cache-{index}" / "c.sqlite"), "--detectors", "mahalanobis"])  # fmt: skip
        assert res.exit_code == 0, res.output
        passes[index] = sum(seen)
    assert passes["true"] == passes["false"]
    assert (tmp_path / "true" / "index").is_dir() and not (tmp_path / "false" / "index").exists()
    assert len(_rows(tmp_path / "true")) == len(
        pd.read_parquet(tmp_path / "true" / "results.parquet")
    )
    assert json.loads((tmp_path / "true" / "run.json").read_text())["summary"]["logs_failed"] == 0
