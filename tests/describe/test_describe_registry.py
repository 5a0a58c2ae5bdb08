"""The DESCRIBERS contract, run over every registry entry.

Every describer declares ``expensive`` / ``needs_images`` and a ``fingerprint``,
names its ``[describe.<name>]`` options type, builds from a config with its
defaults or fails with a one-line ConfigError, receives only its own table,
and describes the frames of one tiny real log (mcap writer) in order, one
description per frame, with one link per camera. ``vlm`` runs against the
loopback fake server; ``owlvit`` runs a tiny random OWL-ViT written by
transformers (tiny_owlvit.py), or the local weights ``LOGSCAN_OWLVIT_WEIGHTS``
names (nothing is downloaded). An entry without a recipe in ``RUN`` fails
``test_every_describer_has_a_run_recipe``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import perception_logs as pl
import pytest
from tiny_owlvit import write_tiny_owlvit

from logscan.config import DescribeConfig, load_config
from logscan.describe import DESCRIBERS, Describer, context_for, describer_from_config
from logscan.errors import ConfigError
from logscan.logs import open_log, sample_frames
from logscan.logs.typestore import ros2_typestore
from logscan.records import PerceptionLink, SceneDescription
from logscan.registry import Registry

NAMES = list(DESCRIBERS.names())
FRONT = "/camera/front/image_raw/compressed"
STATES = {"described", "empty", "unmatched", "no_source"}


@pytest.fixture(scope="module")
def owlvit_weights(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Real local weights when ``LOGSCAN_OWLVIT_WEIGHTS`` names them, else a tiny random model."""
    return os.environ.get("LOGSCAN_OWLVIT_WEIGHTS") or str(
        write_tiny_owlvit(tmp_path_factory.mktemp("owlvit"))
    )


def tiny_log(tmp_path: Path) -> Path:
    """One camera at 10 Hz for 3 s, with JSON perception a few ms behind each frame."""
    ts = ros2_typestore()
    times = pl.camera_times(10.0, 3.0)
    msgs = pl.camera(ts, FRONT, times)
    for t in times:
        payload = {
            "camera": "front",
            "frame_stamp_ns": t,
            "objects": [{"label": "car", "predicate": "on the road", "box": [1, 2, 30, 20]}],
        }
        msgs.append(pl.string(ts, "/perception/scene", t + 20_000_000, payload))
    return pl.write_mcap_cdr(tmp_path / "tiny.mcap", ts, msgs)


def _annotations(server: Any, weights: Callable[[], str]) -> dict[str, Any]:
    return {}


def _vlm(server: Any, weights: Callable[[], str]) -> dict[str, Any]:
    answer = {"objects": [{"label": "car", "predicate": "on the road"}]}
    server.responder = lambda body: json.dumps(answer)
    return {"describe.vlm.base_url": server.base_url, "describe.vlm.model": "vision"}


def _owlvit(server: Any, weights: Callable[[], str]) -> dict[str, Any]:
    return {"describe.owlvit.weights": weights(), "describe.owlvit.objects": ["car"]}


#: Per describer: config overrides for a run here, and the marks that run needs.
RUN: dict[str, tuple[Callable[[Any, Callable[[], str]], dict[str, Any]], list[Any]]] = {
    "annotations": (_annotations, []),
    "vlm": (_vlm, []),
    "relations": (_annotations, []),
    "owlvit": (_owlvit, [pytest.mark.slow]),
}


def test_describers_is_a_lazy_registry_of_classes_named_by_their_key() -> None:
    assert isinstance(DESCRIBERS, Registry)
    assert NAMES == ["annotations", "owlvit", "relations", "vlm"]
    for name in NAMES:
        assert DESCRIBERS[name].name == name


@pytest.mark.parametrize("name", NAMES)
def test_describer_declares_its_capabilities_and_options(name: str) -> None:
    cls = DESCRIBERS[name]
    assert isinstance(cls.expensive, bool) and isinstance(cls.needs_images, bool)
    assert isinstance(inspect.getattr_static(cls, "fingerprint"), property)
    assert callable(cls.from_config)
    assert dataclasses.is_dataclass(cls.Options)
    assert cls.Options.__dataclass_params__.frozen  # type: ignore[attr-defined]
    assert DESCRIBERS.options_type(name) is cls.Options
    assert isinstance(DescribeConfig(describer=name).plugin_options(), cls.Options)


@pytest.mark.parametrize("name", NAMES)
def test_describer_from_config_with_defaults_builds_or_fails_with_a_config_error(
    name: str,
) -> None:
    try:
        describer = describer_from_config(DescribeConfig(describer=name))
    except ConfigError as err:
        assert str(err).strip() and "\n" not in str(err)
        assert name in str(err)
        return
    assert isinstance(describer, Describer) and describer.name == name
    assert isinstance(describer.fingerprint, str) and describer.fingerprint


def test_owlvit_weights_that_are_not_a_model_folder_are_a_config_error(tmp_path: Path) -> None:
    cfg = load_config(None, {"describe.describer": "owlvit", "describe.owlvit.weights": "w"})
    with pytest.raises(ConfigError, match=r"\[describe.owlvit\] weights 'w': no config.json"):
        describer_from_config(cfg.describe)


def test_every_describer_has_a_run_recipe() -> None:
    assert set(RUN) == set(NAMES)


@pytest.mark.parametrize("name", [pytest.param(n, marks=RUN[n][1]) for n in NAMES if n in RUN])
def test_describer_describes_a_tiny_log_in_order_with_one_link_per_camera(
    name: str, llm_server: Any, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    overrides, _ = RUN[name]
    weights = lambda: str(request.getfixturevalue("owlvit_weights"))  # noqa: E731 (built lazily)
    cfg = load_config(None, {"describe.describer": name, **overrides(llm_server, weights)})
    describer = describer_from_config(cfg.describe)
    with open_log(tiny_log(tmp_path)) as log:
        ctx = context_for(log, describer)
        frames = list(sample_frames(log, FRONT, rate_hz=2.0))
        out = describer.describe(frames, ctx)
        links = describer.links(ctx)
        assert isinstance(describer.needed_topics(log.info), list)
    assert len(frames) >= 6 and len(out) == len(frames)
    assert all(isinstance(d, SceneDescription) for d in out)
    assert [d.t_ns for d in out] == [f.t_ns for f in frames]
    assert {d.state for d in out} <= STATES
    assert all(d.state == "described" and "car" in " ".join(d.lines) for d in out)
    assert [link.camera for link in links] == [FRONT]
    assert all(isinstance(link, PerceptionLink) for link in links)
    if not describer.needs_images:  # it must not look at pixels: blank ones change nothing
        blank = [dataclasses.replace(f, image=np.zeros_like(f.image)) for f in frames]
        assert describer.describe(blank, ctx) == out


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.slow] if n == "owlvit" else []) for n in NAMES]
)
def test_describer_gets_only_its_own_table_and_fingerprints_it(
    name: str, request: pytest.FixtureRequest
) -> None:
    """Another describer's options neither reach it nor change its fingerprint."""
    own: dict[str, Any] = {"annotations": {}, "vlm": {"model": "v"}}.get(name, {})
    if name == "owlvit":
        own = {"weights": str(request.getfixturevalue("owlvit_weights"))}
    base = {"describe.describer": name, **{f"describe.{name}.{k}": v for k, v in own.items()}}
    fp = describer_from_config(load_config(None, base).describe).fingerprint
    others = {
        "annotations": ("match", "stamp"),
        "vlm": ("model", "x"),
        "owlvit": ("device", "meta"),
    }
    # relations wraps its source (annotations by default): the source's table is its own too
    source = {"relations": "annotations"}.get(name)
    for other, (key, value) in others.items():
        if other not in (name, source):
            cfg = load_config(None, {**base, f"describe.{other}.{key}": value})
            assert describer_from_config(cfg.describe).fingerprint == fp, other
    # its own options do change it
    mine = {
        "annotations": ("match", "stamp"),
        "vlm": ("max_tokens", 7),
        "owlvit": ("threshold", 0.3),
        "relations": ("horizon", 0.3),
    }
    key, value = mine[name]
    cfg = load_config(None, {**base, f"describe.{name}.{key}": value})
    assert describer_from_config(cfg.describe).fingerprint != fp
