"""The backbone and MiniLM on ONNX Runtime: the torch networks' outputs, exported once, cached."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_IMAGE_SIZE, frames

from logscan.detectors import DetectorBundle, fit_bundle
from logscan.detectors import onnx_runtime as ob
from logscan.detectors.features import FeatureExtractor
from logscan.detectors.mahalanobis import MahalanobisDetector
from logscan.errors import DetectorError

pytestmark = pytest.mark.skipif(not ob.onnx_available(), reason="onnxruntime/onnx not installed")


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh export cache, and no session kept from another test."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(ob, "_SESSIONS", {})
    return tmp_path / "logscan" / "onnx"


def _pair(size: int = TEST_IMAGE_SIZE) -> tuple[FeatureExtractor, FeatureExtractor]:
    return (
        FeatureExtractor(image_size=size, runtime="torch"),
        FeatureExtractor(image_size=size, runtime="onnxruntime"),
    )


def test_onnx_features_equal_torch_features_on_road_and_tile_frames(cache: Path) -> None:
    torch_fx, onnx_fx = _pair()
    images = np.concatenate([frames("road", 12, 40), frames("tiles", 6, 41)])
    a, b = torch_fx.extract(images), onnx_fx.extract(images)
    assert a.logits is not None and b.logits is not None
    assert b.pooled.dtype == np.float32 and b.pooled.shape == a.pooled.shape
    # Measured 1.0e-5 on 640x480 frames at 224 (features of magnitude ~1); far below any
    # difference between frames.
    np.testing.assert_allclose(b.pooled, a.pooled, atol=1e-4, rtol=0)
    np.testing.assert_allclose(b.logits, a.logits, atol=1e-4, rtol=0)
    assert (
        np.abs(a.pooled[:12] - a.pooled[12:].mean(0)).max()
        > 100 * np.abs(b.pooled - a.pooled).max()
    )
    assert onnx_fx.identity()["runtime"] == "onnxruntime"
    assert torch_fx.identity()["runtime"] == "torch"
    assert len(list(cache.glob("*.onnx"))) == 1


def test_export_is_cached_and_a_broken_file_is_exported_again(
    cache: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    _, onnx_fx = _pair()
    probe = frames("road", 3, 42)
    first = onnx_fx.extract(probe).pooled
    (path,) = cache.glob("*.onnx")
    stamp = path.stat().st_mtime_ns

    # A new session (another process) loads the file and does not export.
    def no_export(*_a: object) -> bytes:
        raise AssertionError("exported again")

    monkeypatch.setattr(ob, "_SESSIONS", {})
    monkeypatch.setattr(ob, "_trace", no_export)
    np.testing.assert_array_equal(onnx_fx.extract(probe).pooled, first)
    assert path.stat().st_mtime_ns == stamp

    # A truncated file (a crash of an older writer, a full disk) is exported again, saying so.
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache.parent.parent))
    monkeypatch.setattr(ob, "_SESSIONS", {})
    path.write_bytes(path.read_bytes()[:1000])
    with caplog.at_level(logging.INFO, logger=ob.log.name):
        again = onnx_fx.extract(probe).pooled
    np.testing.assert_array_equal(again, first)
    assert path.stat().st_size > 1_000_000
    assert any("exporting it again" in r.getMessage() for r in caplog.records)


def test_unwritable_cache_runs_the_export_from_memory(
    cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    if os.geteuid() == 0:
        # root writes through directory modes: make the cache folder a file instead
        cache.parent.mkdir(parents=True)
        cache.write_text("not a folder")
    else:
        cache.parent.mkdir(parents=True)
        cache.parent.chmod(0o500)
    torch_fx, onnx_fx = _pair()
    probe = frames("tiles", 2, 43)
    with caplog.at_level(logging.INFO, logger=ob.log.name):
        got = onnx_fx.extract(probe).pooled
    np.testing.assert_allclose(got, torch_fx.extract(probe).pooled, atol=1e-4, rtol=0)
    assert any("running it from memory" in r.getMessage() for r in caplog.records)
    cache.parent.chmod(0o700)


def test_runtime_names_are_checked_and_auto_falls_back_to_torch(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert ob.resolve_runtime("auto") == "onnxruntime"
    assert ob.resolve_runtime("torch") == "torch"
    with pytest.raises(DetectorError, match="unknown runtime 'tensorrt'"):
        ob.resolve_runtime("tensorrt")
    with pytest.raises(DetectorError, match="runtime 'tensorrt'"):
        MahalanobisDetector(runtime="tensorrt")
    monkeypatch.setattr(ob, "onnx_available", lambda: False)
    assert ob.resolve_runtime("auto") == "torch"
    assert MahalanobisDetector().runtime == "torch"
    with pytest.raises(DetectorError, match="needs the 'onnxruntime' and 'onnx' packages"):
        ob.resolve_runtime("onnxruntime")


def test_a_bundle_keeps_the_runtime_it_was_calibrated_with(tmp_path: Path, cache: Path) -> None:
    train = frames("road", 24, 44)
    groups = [f"log{i // 6}" for i in range(len(train))]
    bundle = fit_bundle(
        ["mahalanobis"],
        images=train,
        descriptions=None,
        config={"mahalanobis": {"image_size": TEST_IMAGE_SIZE}},
        image_groups=groups,
    )
    assert bundle["mahalanobis"].get_config()["runtime"] == "onnxruntime"  # "auto", resolved
    bundle.save(tmp_path / "b")
    assert DetectorBundle.load(tmp_path / "b")["mahalanobis"].runtime == "onnxruntime"
    # A bundle saved before the runtime was a setting was calibrated on torch: it loads so.
    meta_path = tmp_path / "b" / "mahalanobis" / "detector.json"
    meta = json.loads(meta_path.read_text())
    del meta["config"]["runtime"]
    meta_path.write_text(json.dumps(meta))
    old = DetectorBundle.load(tmp_path / "b")["mahalanobis"]
    assert old.runtime == "torch"
    probe = frames("tiles", 4, 45)
    np.testing.assert_allclose(
        old.score_samples(old.features(probe)),
        bundle.score("mahalanobis", probe),
        rtol=1e-3,
    )


TEXTS = [
    "stop sign",
    "a traffic light carried on the bed of a truck",
    "the white USB cable coiled on the table beside the bowl",
    "Ünïcode café 東京 — 'quoted' & <escaped>",
    "word " * 700,  # past the 512 positions: truncated alike
    "",
]


def test_onnx_text_vectors_equal_transformers_vectors(cache: Path) -> None:
    from transformers import AutoTokenizer

    from logscan.detectors.text import TextEncoder

    torch_enc, onnx_enc = TextEncoder(runtime="torch"), TextEncoder(runtime="onnxruntime")
    a, b = torch_enc.encode(TEXTS), onnx_enc.encode(TEXTS)
    assert b.dtype == np.float32 and b.shape == (len(TEXTS), 384)
    # Measured 2.2e-7; distances are rounded to 1e-5 (text.DISTANCE_DECIMALS).
    np.testing.assert_allclose(b, a, atol=2e-6, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-6)
    assert (a[0] @ a[1]) < 0.9  # different texts are far apart: the bound is not trivial
    # The same token ids as transformers' BERT tokenizer (truncation at 512, no padding).
    tok = AutoTokenizer.from_pretrained(torch_enc.model_path, local_files_only=True)
    for text in TEXTS:
        assert (
            onnx_enc._onnx.tokenizer.encode(text).ids
            == tok([text], truncation=True)["input_ids"][0]
        ), text
    assert len(list(cache.glob("minilm-*.onnx"))) == 1


def test_an_embedding_bundle_saved_before_the_runtime_loads_on_torch(tmp_path: Path) -> None:
    from logscan.detectors.embedding import EmbeddingDetector
    from logscan.records import SceneDescription, SceneObject

    descs = [
        SceneDescription((SceneObject(w),), "t")
        for w in ("car", "truck", "bus", "tree", "car", "van", "bus", "tree")
    ]
    det = EmbeddingDetector(background="none").fit(descs)
    assert det.get_config()["runtime"] == "onnxruntime"
    # a user's own text model runs on torch unless ONNX Runtime is asked for by name
    assert EmbeddingDetector(model_path=str(tmp_path)).runtime == "torch"
    assert EmbeddingDetector(model_path=str(tmp_path), runtime="onnxruntime").runtime == (
        "onnxruntime"
    )
    det.save(tmp_path / "e")
    meta_path = tmp_path / "e" / "detector.json"
    meta = json.loads(meta_path.read_text())
    del meta["config"]["runtime"]
    meta_path.write_text(json.dumps(meta))
    assert EmbeddingDetector.load(tmp_path / "e").runtime == "torch"


def test_a_broken_onnxruntime_install_falls_back_to_torch_saying_so(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import builtins
    import sys

    real_import = builtins.__import__

    def broken(name: str, *a: object, **kw: object) -> object:
        if name == "onnxruntime":
            raise ImportError("libonnxruntime.so: cannot open shared object file")
        return real_import(name, *a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(ob, "_AVAILABLE", [])
    monkeypatch.delitem(sys.modules, "onnxruntime", raising=False)
    monkeypatch.setattr(builtins, "__import__", broken)
    with caplog.at_level(logging.WARNING, logger=ob.log.name):
        assert ob.resolve_runtime("auto") == "torch"
    assert ob.onnx_available() is False
    (line,) = [r.getMessage() for r in caplog.records]
    assert "does not import" in line and "libonnxruntime.so" in line


def test_an_export_removes_the_older_versions_graphs_of_the_same_network(
    cache: Path, tmp_path: Path
) -> None:
    from logscan.detectors.features import LITE0_SHA256

    cache.mkdir(parents=True)
    name = f"efficientnet-lite0-{TEST_IMAGE_SIZE}-{LITE0_SHA256[:8]}"
    older = cache / f"{name}-0123456789abcdef.onnx"  # what an older torch or onnx wrote
    other_size = cache / f"efficientnet-lite0-224-{LITE0_SHA256[:8]}-0123456789abcdef.onnx"
    other_net = cache / "minilm-1234abcd-0123456789abcdef.onnx"
    for p in (older, other_size, other_net):
        p.write_bytes(b"stale")
    _, onnx_fx = _pair()
    onnx_fx.extract(frames("road", 1, 46))
    assert not older.exists() and other_size.exists() and other_net.exists()
    (current,) = cache.glob(f"{name}-*.onnx")  # the new graph alone
    assert current != older and current.stat().st_size > 1_000_000
    # The text encoder's graph is keyed by the weights' content, not their path: the same
    # model in another virtual environment reuses it.
    weights = tmp_path / "w.bin"
    weights.write_bytes(bytes(range(256)) * 20000)
    copy = tmp_path / "elsewhere" / "w.bin"
    copy.parent.mkdir()
    copy.write_bytes(weights.read_bytes())
    assert ob.content_tag(weights) == ob.content_tag(copy)
    copy.write_bytes(weights.read_bytes()[:-1] + b"x")
    assert ob.content_tag(weights) != ob.content_tag(copy)
