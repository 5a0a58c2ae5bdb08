"""Generation is deterministic, matches the committed files, and draws what ground truth says."""

from __future__ import annotations

import sys
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest
from samples_reading import SAMPLES, topics
from typer.testing import CliRunner

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from logscan.cli import COMMAND_GROUP, build_app
from logscan.errors import LogscanError
from logscan_samplegen import generate_samples, select
from logscan_samplegen.drive_world import DriveWorld
from logscan_samplegen.render_drive import render_frame
from logscan_samplegen.render_manip import ManipEpisode, render_manip
from logscan_samplegen.scenarios import DISTRACTORS, SAMPLE_SET

#: One log per format and camera kind: foxglove, db3, lz4 bag, plain bag, raw-image MCAP.
SUBSET = [
    "drive/anomalous_traffic_light_02",
    "drive/strange_object_02",
    "drive/strange_object_04",
    "manip/semantic_distractor_04",
    "drive/anomalous_stop_sign_02",
]


def _tree(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def subset_a(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("a")
    generate_samples(root, SUBSET)
    return root


@pytest.mark.slow
def test_generate_samples_rerun_is_byte_identical(subset_a: Path, tmp_path: Path) -> None:
    generate_samples(tmp_path, SUBSET)
    a, b = _tree(subset_a), _tree(tmp_path)
    assert sorted(a) == sorted(b)
    assert len(a) >= len(SUBSET) + 2  # logs (db3: 2 files) + groundtruth + contact sheet
    for name in a:
        assert a[name] == b[name], name


@pytest.mark.skipif(
    not (SAMPLES / "groundtruth.json").exists(), reason="sample_logs/ not generated"
)
def test_generate_samples_matches_committed_sample_logs(subset_a: Path) -> None:
    for spec in select(SUBSET):
        target = subset_a / spec.relpath
        files = sorted(target.iterdir()) if target.is_dir() else [target]
        for f in files:
            rel = f.relative_to(subset_a)
            assert f.read_bytes() == (SAMPLES / rel).read_bytes(), (
                f"{rel} differs from the committed file: rerun `logscan samples sample_logs`"
            )


def test_generate_samples_writes_groundtruth_for_the_subset(subset_a: Path) -> None:
    import json

    doc = json.loads((subset_a / "groundtruth.json").read_text())
    assert sorted(doc["logs"]) == sorted(s.relpath for s in select(SUBSET))
    assert (subset_a / "contact_sheet.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "/camera/front/image_raw" in topics(subset_a / "drive/anomalous_stop_sign_02.mcap")


def test_select_rejects_unknown_log_names() -> None:
    with pytest.raises(LogscanError, match="unknown sample log"):
        select(["drive/no_such_log"])


def _anomaly_pixels(spec_name: str) -> None:
    """Removing the anomaly changes pixels only inside its reported box, and some inside it."""
    spec = next(s for s in SAMPLE_SET if s.name == spec_name)
    world = DriveWorld(spec)
    checked = 0
    for t in np.arange(0.0, spec.duration_s, 0.5):
        img, seen = render_frame(world, float(t))
        hits = [s for s in seen if s.thing.anomaly and s.visible]
        if not hits:
            continue
        item = hits[0]
        owner = next(th for th in world.things if th is item.thing or item.thing in th.parts)
        saved_parts, saved_things = list(owner.parts), list(world.things)
        if owner is item.thing:
            world.things.remove(owner)
        else:
            owner.parts.remove(item.thing)
        try:
            clean, _ = render_frame(world, float(t))
        finally:
            owner.parts[:] = saved_parts
            world.things[:] = saved_things
        changed = np.any(img != clean, axis=2)
        assert item.clipped is not None
        x0, y0, x1, y1 = item.clipped
        inside = np.zeros_like(changed)
        inside[
            max(0, int(y0) - 2) : int(np.ceil(y1)) + 2, max(0, int(x0) - 2) : int(np.ceil(x1)) + 2
        ] = True
        if spec.scenario == "anomalous_traffic_light":  # its pallet and straps reach past its box
            bw = x1 - x0
            inside[
                max(0, int(y0) - 2) : int(y1 + 0.1 * (y1 - y0)) + 3,
                max(0, int(x0 - 0.3 * bw) - 2) : int(np.ceil(x1 + 0.3 * bw)) + 2,
            ] = True
        assert changed.sum() > 0.15 * (x1 - x0) * (y1 - y0), (spec_name, t)
        assert not (changed & ~inside).any(), (spec_name, t)
        checked += 1
    assert checked >= 8


@pytest.mark.parametrize(
    "name",
    [
        "drive/anomalous_stop_sign_01",
        "drive/anomalous_stop_sign_02",
        "drive/anomalous_traffic_light_01",
        "drive/strange_object_01",
        "drive/strange_object_02",
        "drive/strange_object_03",
        "drive/strange_object_04",
        "drive/strange_object_05",
    ],
)
def test_render_frame_draws_anomaly_inside_its_box(name: str) -> None:
    _anomaly_pixels(name)


def test_render_manip_draws_each_item_in_its_box() -> None:
    spec = next(s for s in SAMPLE_SET if s.name == "manip/semantic_distractor_01")
    ep = ManipEpisode(spec)
    img, items = render_manip(ep, 0.0)
    table = np.array([200, 185, 160], dtype=np.uint8)
    for it in items:
        x0, y0, x1, y1 = (round(v) for v in it.box())
        patch = img[y0:y1, x0:x1]
        assert np.any(np.abs(patch.astype(int) - table).sum(axis=2) > 60), it.label


def test_distractor_table_matches_paper() -> None:
    assert len(DISTRACTORS) == 24
    semantic = [d for d in DISTRACTORS if d.semantic]
    assert len(semantic) == 15 and len(DISTRACTORS) - len(semantic) == 9
    spatula = next(d for d in DISTRACTORS if d.name == "spatula with purple head")
    assert spatula.imitates == (("block", "purple"),)


def _declared_samples_entry_point() -> EntryPoint:
    """The ``logscan samples`` entry point exactly as tools/samplegen/pyproject.toml declares it."""
    doc = tomllib.loads((Path(__file__).parents[2] / "tools/samplegen/pyproject.toml").read_text())
    value = doc["project"]["entry-points"][COMMAND_GROUP]["samples"]
    return EntryPoint(name="samples", value=value, group=COMMAND_GROUP)


def test_cli_samples_writes_requested_log(tmp_path: Path) -> None:
    # the CLI as an install of tools/samplegen builds it: through the declared entry point
    app = build_app([_declared_samples_entry_point()])
    result = CliRunner().invoke(
        app, ["samples", str(tmp_path), "--only", "manip/baseline_01", "--no-contact-sheet"]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "manip/baseline_01.mcap").stat().st_size > 10_000
    assert not (tmp_path / "contact_sheet.png").exists()
    bad = CliRunner().invoke(app, ["samples", str(tmp_path), "--only", "nope"])
    assert bad.exit_code == 1 and "unknown sample log" in bad.output


@pytest.mark.skipif(
    not (SAMPLES / "groundtruth.json").exists(), reason="sample_logs/ not generated"
)
@pytest.mark.parametrize(
    "name",
    ["drive/anomalous_stop_sign_02", "drive/strange_object_04", "drive/anomalous_traffic_light_02"],
)
def test_logged_camera_frames_are_the_rendered_rgb_images(name: str) -> None:
    import cv2
    from samples_reading import messages

    spec = next(s for s in SAMPLE_SET if s.name == name)
    path = SAMPLES / spec.relpath
    topic = "/camera/front/image_raw" if spec.camera == "raw" else "/camera/front/image/compressed"
    world = DriveWorld(spec)
    for k, (t_ns, msg) in enumerate(messages(path, topic)):
        if k % 40:
            continue
        ref, _ = render_frame(world, (t_ns - spec.start_ns) / 1e9)
        if spec.camera == "raw":
            assert msg.encoding == "rgb8"
            img = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.width, 3)
            assert np.array_equal(img, ref)
        else:
            bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), dtype=np.uint8), cv2.IMREAD_COLOR)
            img = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            assert np.abs(img.astype(int) - ref).mean() < 5.0  # JPEG q72 of the same RGB frame
