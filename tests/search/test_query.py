"""The query side without a scan: filters, run folders, like-specs, weights."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from logscan.errors import ConfigError
from logscan.search.query import _weight, parse_where, resolve_runs
from logscan.search.schema import SearchError


def test_where_clauses_become_one_sql_filter() -> None:
    w = parse_where(["profile=driving", "camera=/camera/front/*", "time=10..30", "flagged"])
    assert w.sql == (
        "profile = 'driving' AND topic LIKE '/camera/front/%' AND t_s >= 10.0 AND t_s <= 30.0 "
        "AND flagged = true"
    )
    assert not w.unreviewed
    assert parse_where("log=it's.mcap, unreviewed").sql == "log = 'it''s.mcap'"  # quoted
    assert parse_where("unreviewed").unreviewed
    assert parse_where("time=..5s").sql == "t_s <= 5.0"
    assert parse_where([]).sql == ""


@pytest.mark.parametrize("bad", ["colour=red", "time=5", "time=a..b", "profile", "flagged=yes"])
def test_a_bad_where_clause_is_one_config_error(bad: str) -> None:
    with pytest.raises(ConfigError, match="--where"):
        parse_where(bad)


def test_runs_resolve_from_run_folders_and_folders_of_runs(tmp_path: Path) -> None:
    for name in ("a", "b/c", "b/d/e"):
        (tmp_path / name).mkdir(parents=True)
        (tmp_path / name / "run.json").write_text(json.dumps({"root": "/logs"}))
    (tmp_path / "b" / "find-x").mkdir()
    (tmp_path / "b" / "find-x" / "run.json").write_text("{}")
    (tmp_path / "b" / "find-x" / "find.json").write_text("{}")  # a find result is not searched
    got = resolve_runs([tmp_path / "a", tmp_path / "b", tmp_path / "a"])
    assert got == [(tmp_path / p).resolve() for p in ("a", "b/c", "b/d/e")]
    (tmp_path / "b" / "find-x" / "find.json").write_text(
        json.dumps({"runs": [str(tmp_path / "b" / "c")]})
    )
    assert resolve_runs([tmp_path / "b" / "find-x"]) == [(tmp_path / "b" / "c").resolve()]
    with pytest.raises(ConfigError, match="no such file or directory"):
        resolve_runs([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SearchError, match="not a logscan run directory, and no run inside it"):
        resolve_runs([tmp_path / "empty"])


def test_the_weight_follows_by_and_what_the_query_has() -> None:
    assert _weight(None, 0.3, text=True, image=True) == 0.3
    assert _weight("image", 0.3, text=True, image=True) == 1.0
    assert _weight("text", 0.3, text=True, image=True) == 0.0
    assert _weight("both", 0.3, text=False, image=True) == 1.0  # unobserved: its pixels only
    with pytest.raises(SearchError, match="no description"):
        _weight("text", 0.5, text=False, image=True)
    with pytest.raises(ConfigError, match=r"--weight 1\.5"):
        _weight("both", 1.5, text=True, image=True)
