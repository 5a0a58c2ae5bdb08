"""Per-log incremental scanning: reuse unchanged logs, rescan changed ones, drop removed ones."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

import logscan.logs
import logscan.pipeline.log_scan as log_scan
from logscan.config import load_config
from logscan.outputs.report_data import log_page_relpath
from logscan.outputs.sinks import recording_relpath
from logscan.pipeline import scan
from logscan.pipeline.context import ScanContext
from logscan.pipeline.incremental import (
    EDGE_BYTES,
    PARTS_DIR,
    PartStore,
    log_fingerprint,
    settings_key,
)
from logscan.pipeline.records import LogOutcome, LogResult, LogStats

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs" / "manip"
LOGS = ("baseline_03.mcap", "neutral_distractor_03.mcap", "neutral_distractor_09.bag")
#: No LLM, no nominal set (no detector fitting): the scan is sample, describe, outputs.
BASE: dict[str, Any] = {"llm.backend": "none", "scan.rate_hz": 1.0}


def _config(tmp: Path, **extra: Any) -> Any:
    return load_config(None, {**BASE, "scan.cache": str(tmp / "cache.sqlite"), **extra})


def _tree(dest: Path) -> Path:
    dest.mkdir(parents=True)
    for name in LOGS:
        shutil.copy2(SAMPLES / name, dest / name)
    return dest


def _meta(run: Path) -> dict[str, Any]:
    return json.loads((run / "run.json").read_text())


def _table(run: Path) -> pd.DataFrame:
    return pd.read_parquet(run / "results.parquet")


def _mtimes(run: Path, sub: str) -> dict[str, int]:
    return {p.relative_to(run).as_posix(): p.stat().st_mtime_ns for p in (run / sub).rglob("*")}


@pytest.fixture(scope="module")
def cold(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """One cold scan of the three-log tree: (tree, run dir); tests work on copies."""
    base = tmp_path_factory.mktemp("incremental")
    tree = _tree(base / "tree")
    run = base / "run"
    scan(tree, _config(base), out=run)
    return tree, run


@pytest.fixture
def work(cold: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    tree, run = cold
    t, r = tmp_path / "tree", tmp_path / "run"
    shutil.copytree(tree, t)  # copy2 keeps the logs' mtimes, so the fingerprints match
    shutil.copytree(run, r)
    shutil.copy2(run.parent / "cache.sqlite", tmp_path / "cache.sqlite")
    return t, r


@pytest.fixture
def no_open(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Record every log the scan opens (a reused log must not be among them)."""
    opened: list[str] = []
    real = logscan.logs.open_log

    def spy(path: Any, *a: Any, **kw: Any) -> Any:
        opened.append(Path(path).name)
        return real(path, *a, **kw)

    monkeypatch.setattr(logscan.logs, "open_log", spy)
    yield opened


def test_cold_scan_stores_one_part_per_log(cold: tuple[Path, Path]) -> None:
    _, run = cold
    meta = _meta(run)
    assert meta["incremental"] == {
        "logs_reused": 0,
        "logs_skipped_unchanged": 0,
        "logs_rescanned": 3,
        "logs_removed": 0,
        "removed": [],
        "outputs_kept": False,
    }
    parts = sorted(json.loads(p.read_text())["name"] for p in (run / PARTS_DIR).glob("*/part.json"))
    assert parts == sorted(LOGS)
    assert len(_table(run)) > 0 and set(_table(run)["log"]) == set(LOGS)


def test_warm_rescan_reuses_every_log_without_opening_it(
    work: tuple[Path, Path], no_open: list[str]
) -> None:
    tree, run = work
    before = _table(run)
    rrd, thumbs = _mtimes(run, "recordings"), _mtimes(run, "thumbs")
    result = scan(tree, _config(run.parent), out=run)
    assert no_open == []
    assert result.summary["logs_reused"] == 3 and result.summary["logs_rescanned"] == 0
    assert result.summary["frames"] == len(before)
    assert result.summary["describe_computations"] == 0  # no work redone
    pd.testing.assert_frame_equal(_table(run), before)
    assert _mtimes(run, "recordings") == rrd and _mtimes(run, "thumbs") == thumbs
    assert set(_meta(run)["rrd"]) == set(LOGS)
    assert set(_meta(run)["logs"]) == set(LOGS)


def test_rescan_keeps_the_pages_whose_inputs_did_not_change(work: tuple[Path, Path]) -> None:
    tree, run = work
    scan(tree, _config(run.parent), out=run)  # the copy's pages name another run folder
    pages = _mtimes(run, "logs")
    index = (run / "index.html").stat().st_mtime_ns
    scan(tree, _config(run.parent), out=run)
    assert _mtimes(run, "logs") == pages  # nothing a log page shows changed: not rewritten
    assert (run / "index.html").stat().st_mtime_ns != index  # the index shows the scan time


def test_unchanged_tree_takes_the_run_table_touched_log_joins_the_parts(
    work: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from logscan.outputs.part_tables import PARTS_ATTR
    from logscan.pipeline.incremental import StoredLog

    tree, run = work
    read: list[str] = []
    real = StoredLog.table
    monkeypatch.setattr(
        StoredLog, "table", lambda self: read.append(self.result.name) or real(self)
    )
    before = _table(run)
    assert [n for n, _ in before.attrs[PARTS_ATTR]] == sorted(LOGS)  # the parts it was joined from
    scan(tree, _config(run.parent), out=run)
    assert read == []  # no part table read: the run's table was made of exactly these parts
    pd.testing.assert_frame_equal(_table(run), before)
    os.utime(tree / LOGS[1])  # one log changes: the others' rows come from their parts
    scan(tree, _config(run.parent), out=run)
    assert sorted(read) == sorted(n for n in LOGS if n != LOGS[1])
    after = _table(run)
    cols = ["log", "topic", "t_ns", "digest", "description", "interval_id", "thumb"]
    pd.testing.assert_frame_equal(after[cols], before[cols])
    read.clear()
    part = next(p for p in (run / PARTS_DIR).glob("*/part.json") if LOGS[0] in p.read_text())
    doc = json.loads(part.read_text())
    table = pd.read_parquet(run / "results.parquet")
    table.attrs[PARTS_ATTR] = [
        [n, "0" * 64 if n == LOGS[0] else d] for n, d in table.attrs[PARTS_ATTR]
    ]
    table.to_parquet(run / "results.parquet", index=False)  # a table of another part of LOGS[0]
    scan(tree, _config(run.parent), out=run)
    assert sorted(read) == sorted(LOGS) and doc["results_sha256"] != "0" * 64  # not taken


def test_touching_one_log_rescans_that_log_only(
    work: tuple[Path, Path], no_open: list[str]
) -> None:
    tree, run = work
    before = _table(run)
    rrd = _mtimes(run, "recordings")
    touched = tree / LOGS[1]
    st = touched.stat()
    os.utime(touched, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    result = scan(tree, _config(run.parent), out=run)
    assert no_open == [LOGS[1]]
    assert _meta(run)["incremental"]["logs_rescanned"] == 1
    assert result.summary["logs_reused"] == 2
    pd.testing.assert_frame_equal(_table(run), before)  # same content, same results
    after = _mtimes(run, "recordings")
    mine = recording_relpath(LOGS[1])
    assert after[mine] != rrd[mine]
    assert {k: v for k, v in after.items() if k != mine} == {
        k: v for k, v in rrd.items() if k != mine
    }


def test_removed_log_leaves_the_run(work: tuple[Path, Path], no_open: list[str]) -> None:
    tree, run = work
    gone = LOGS[2]
    thumbs_of_gone = [t for t in _table(run).query("log == @gone")["thumb"] if t]
    assert thumbs_of_gone and all((run / t).is_file() for t in thumbs_of_gone)
    assert (run / log_page_relpath(gone)).is_file()
    (tree / gone).unlink()
    result = scan(tree, _config(run.parent), out=run)
    assert no_open == []
    assert _meta(run)["incremental"]["removed"] == [gone]
    assert result.summary["logs_removed"] == 1 and result.summary["logs"] == 2
    assert gone not in set(_table(run)["log"]) and gone not in _meta(run)["rrd"]
    assert not (run / recording_relpath(gone)).exists()
    assert not (run / log_page_relpath(gone)).exists()
    assert not any((run / t).exists() for t in thumbs_of_gone)
    names = [json.loads(p.read_text())["name"] for p in (run / PARTS_DIR).glob("*/part.json")]
    assert sorted(names) == sorted(LOGS[:2])


def test_changed_setting_rescans_every_log(work: tuple[Path, Path]) -> None:
    tree, run = work
    before = len(_table(run))
    result = scan(tree, _config(run.parent, **{"scan.rate_hz": 0.5}), out=run)
    assert result.summary["logs_rescanned"] == 3 and result.summary["logs_reused"] == 0
    assert len(_table(run)) == result.summary["frames"] < before  # sampled at the new rate
    # and where only the executor or the cache changes, nothing is rescanned
    again = scan(tree, _config(run.parent, **{"scan.rate_hz": 0.5, "llm.concurrency": 2}), out=run)
    assert again.summary["logs_reused"] == 3


def test_crashed_scan_resumes_from_the_finished_logs(
    cold: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tree, cold_run = cold
    run = tmp_path / "run"
    calls: list[str] = []
    real = log_scan.scan_one

    def crash_on_second(ctx: Any, path: Path, name: str, *a: Any, **kw: Any) -> Any:
        calls.append(name)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the process dies mid-scan
        return real(ctx, path, name, *a, **kw)

    monkeypatch.setattr(log_scan, "scan_one", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        scan(tree, _config(cold_run.parent), out=run)
    monkeypatch.setattr(log_scan, "scan_one", real)
    assert len(list((run / PARTS_DIR).glob("*/part.json"))) == 1
    result = scan(tree, _config(cold_run.parent), out=run)
    assert result.summary["logs_reused"] == 1 and result.summary["logs_rescanned"] == 2
    cols = ["log", "topic", "t_ns", "digest", "description", "interval_id"]
    pd.testing.assert_frame_equal(_table(run)[cols], _table(cold_run)[cols])


def test_damaged_part_is_rescanned_with_a_note(work: tuple[Path, Path]) -> None:
    tree, run = work
    part = next(
        p.parent
        for p in (run / PARTS_DIR).glob("*/part.json")
        if json.loads(p.read_text())["name"] == LOGS[0]
    )
    (part / "results.parquet").write_bytes(b"not parquet")
    result = scan(tree, _config(run.parent), out=run)
    assert result.summary["logs_rescanned"] == 1 and result.summary["logs_reused"] == 2
    assert any(LOGS[0] in n and "unreadable" in n for n in result.summary["notes"])


def test_missing_recording_means_rescan(work: tuple[Path, Path]) -> None:
    tree, run = work
    (run / recording_relpath(LOGS[0])).unlink()
    result = scan(tree, _config(run.parent), out=run)
    assert result.summary["logs_rescanned"] == 1
    assert (run / recording_relpath(LOGS[0])).is_file()


def test_fingerprint_sees_size_mtime_and_both_ends(tmp_path: Path) -> None:
    f = tmp_path / "a.mcap"
    data = bytearray(os.urandom(3 * EDGE_BYTES))
    f.write_bytes(data)
    os.utime(f, ns=(1, 10**18))
    fp = log_fingerprint(f)
    assert log_fingerprint(f) == fp
    for pos in (0, len(data) - 1):  # the header end and the summary end
        changed = bytearray(data)
        changed[pos] ^= 0xFF
        f.write_bytes(changed)
        os.utime(f, ns=(1, 10**18))  # same size, same mtime: the hash still differs
        assert log_fingerprint(f) != fp
    f.write_bytes(data)
    os.utime(f, ns=(1, 10**18 + 1))
    assert log_fingerprint(f) != fp


def test_fingerprint_of_a_bag_folder_covers_every_file(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "bag_0.db3").write_bytes(b"x" * 100)
    fp = log_fingerprint(bag)
    (bag / "bag_1.db3").write_bytes(b"y")
    assert log_fingerprint(bag) != fp


def test_settings_key_follows_the_nominal_logs(tmp_path: Path) -> None:
    nominal = _tree(tmp_path / "nominal")
    ctx = ScanContext.from_config(_config(tmp_path))
    key = settings_key(ctx, nominal)
    assert settings_key(ctx, nominal) == key
    assert settings_key(ctx, None) != key
    st = (nominal / LOGS[0]).stat()
    os.utime(nominal / LOGS[0], ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert settings_key(ctx, nominal) != key


def test_settings_key_follows_the_describers_rules(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """New relation rules in the same logscan version rescan every log (the describer's
    fingerprint carries RELATIONS_VERSION), not reuse descriptions made by the old ones."""
    from logscan.describe import relations

    cfg = _config(tmp_path, **{"describe.describer": "relations"})
    key = settings_key(ScanContext.from_config(cfg), None)
    assert settings_key(ScanContext.from_config(cfg), None) == key
    monkeypatch.setattr(relations, "RELATIONS_VERSION", relations.RELATIONS_VERSION + 1)
    assert settings_key(ScanContext.from_config(cfg), None) != key


def test_settings_key_follows_the_detectors_behaviour_versions(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Parts scored by an older version of a detector are rescanned, not mixed with new scores."""
    from logscan import versions

    cfg = _config(tmp_path, **{"scan.detectors": ["embedding"]})
    key = settings_key(ScanContext.from_config(cfg), None)
    monkeypatch.setitem(versions.DETECTOR_BEHAVIOUR, "embedding", 99)
    bumped = settings_key(ScanContext.from_config(cfg), None)
    assert bumped != key
    monkeypatch.setitem(versions.DETECTOR_BEHAVIOUR, "mahalanobis", 2)  # a detector not scored
    assert settings_key(ScanContext.from_config(cfg), None) == bumped


def test_a_log_whose_llm_failed_is_not_stored(tmp_path: Path) -> None:
    log = tmp_path / "x.mcap"
    shutil.copy2(SAMPLES / LOGS[0], log)
    store = PartStore(tmp_path / "run", "k")
    store.plan([log], ["x.mcap"])
    res = LogResult("x.mcap", "manipulation", (), (), LogStats(llm_failed=1))
    kept = store.save(
        LogOutcome("x.mcap", res, None, res.stats), detectors={}, models=[], recording=None
    )
    assert kept is False and not (tmp_path / "run" / PARTS_DIR).exists()
    res = LogResult("x.mcap", "manipulation", (), (), LogStats())
    kept = store.save(
        LogOutcome("x.mcap", res, None, res.stats), detectors={}, models=[], recording=None
    )
    assert kept is True
    assert store.plan([log], ["x.mcap"]).reused.keys() == {"x.mcap"}


def test_new_interval_ids_start_after_the_reused_ones() -> None:
    from logscan.pipeline.incremental import Plan, StoredLog
    from logscan.records import Interval

    def stored(name: str, ids: list[int]) -> StoredLog:
        ivs = tuple(Interval(i, name, "/cam", 0, 1, 1, ("d",), 0, 1.0) for i in ids)
        result = LogResult(name, "driving", (), ivs, LogStats())
        return StoredLog(result, Path("unused.parquet"), "", {}, (), None)

    plan = Plan()
    assert plan.next_interval_id() == 0
    plan.reused = {"a": stored("a", [3, 4]), "b": stored("b", [7])}
    assert plan.next_interval_id() == 8


def test_a_log_without_frames_is_reused_too(tmp_path: Path) -> None:
    from logscan.outputs.part_tables import thumbs_of

    empty = pd.DataFrame({"log": pd.Series([], dtype="string")})
    assert thumbs_of(empty) == []  # nothing to check: the part is reusable
    assert thumbs_of(pd.DataFrame({"log": ["a"]})) is None  # stored without thumbnails
    assert thumbs_of(pd.DataFrame({"log": ["a"], "thumb": ["thumbs/a.jpg"]})) == ["thumbs/a.jpg"]
