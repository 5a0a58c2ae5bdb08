"""Ground truth for evaluation: sidecar JSON / CSV files and ``/groundtruth`` topics.

Three sources give the same record, :class:`LogTruth`, one per log:

* a JSON sidecar in the ``sample_logs/groundtruth.json`` format;
* a CSV sidecar, one row per anomaly interval (see ``docs/evaluation.md``);
* the ``/groundtruth/anomaly`` topic of the logs themselves. This module never
  opens a log (it must not import ``logscan.logs``): the caller reads the
  messages and hands their ``(log_time_ns, json_text)`` pairs to
  :func:`truth_from_topic`.

Logs are matched to the results' ``log`` column by relative path, falling back
to a unique basename (then a unique stem), so a sidecar written for another
root still applies.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from logscan.errors import ConfigError

Domain = Literal["driving", "manipulation"]

#: Topic carrying per-frame ground truth (``std_msgs/String`` JSON).
GROUNDTRUTH_TOPIC = "/groundtruth/anomaly"
#: Topic carrying the manipulation episode's outcome (``std_msgs/String`` JSON).
OUTCOME_TOPIC = "/episode/outcome"

#: The paper's driving scenario classes.
KNOWN_DRIVING = (
    "nominal_stop_sign",
    "nominal_traffic_light",
    "anomalous_stop_sign",
    "anomalous_traffic_light",
    "strange_object",
)
#: Scenario names of the manipulation domain (the paper's task variants).
MANIPULATION_SCENARIOS = ("baseline", "neutral_distractor", "semantic_distractor")

_TRUE = {"true", "1", "yes", "y", "t"}
_FALSE = {"false", "0", "no", "n", "f"}


@dataclass(frozen=True, slots=True)
class LogTruth:
    """What is known to be true about one log.

    ``anomaly_intervals`` are inclusive ``[start_ns, end_ns]`` log-time spans
    during which a semantic anomaly is in view. ``success`` is the task outcome
    of a manipulation episode (``None`` when unknown).
    """

    log: str
    domain: Domain
    scenario: str
    anomaly_intervals: tuple[tuple[int, int], ...] = ()
    success: bool | None = None
    distractor: str | None = None


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """Ground truth of a set of logs, keyed by path relative to the scanned root."""

    logs: Mapping[str, LogTruth]
    source: str = ""

    def to_json(self) -> dict[str, Any]:
        """The sidecar JSON form (``version`` 1), e.g. to save topic-derived truth."""
        return {
            "version": 1,
            "logs": {
                k: {
                    "domain": t.domain,
                    "scenario": t.scenario,
                    "anomaly_intervals": [list(iv) for iv in t.anomaly_intervals],
                    "success": t.success,
                    "distractor": t.distractor,
                }
                for k, t in sorted(self.logs.items())
            },
        }


# -- parsing helpers ---------------------------------------------------------


def _domain(value: Any, where: str) -> Domain:
    if value == "driving":
        return "driving"
    if value == "manipulation":
        return "manipulation"
    raise ConfigError(f"{where}: domain must be 'driving' or 'manipulation', got {value!r}")


def _interval(value: Any, where: str) -> tuple[int, int]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(f"{where}: an anomaly interval must be [start_ns, end_ns], got {value!r}")
    try:
        start, end = (int(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: interval bounds must be integer ns, got {value!r}") from err
    if end < start:
        raise ConfigError(f"{where}: interval ends before it starts: {value!r}")
    return start, end


def _bool_or_none(value: Any, where: str) -> bool | None:
    if value is None or isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text == "" or text in {"null", "none", "na", "nan"}:
        return None
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise ConfigError(f"{where}: success must be true/false or empty, got {value!r}")


def _sorted_intervals(intervals: Iterable[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    return tuple(sorted(set(intervals)))


# -- sidecar files -------------------------------------------------------------


def parse_groundtruth_json(data: Any, source: str = "<json>") -> GroundTruth:
    """Parse the JSON sidecar's content (already decoded)."""
    if not isinstance(data, Mapping) or not isinstance(data.get("logs"), Mapping):
        raise ConfigError(f"{source!r}: ground truth JSON needs an object with a 'logs' object")
    if data.get("version", 1) != 1:
        raise ConfigError(f"{source!r}: unsupported ground truth version {data.get('version')!r}")
    logs: dict[str, LogTruth] = {}
    for rel, entry in data["logs"].items():
        where = f"{source!r} log {rel!r}"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: entry must be an object, got {entry!r}")
        if "scenario" not in entry:
            raise ConfigError(f"{where}: missing 'scenario'")
        intervals = entry.get("anomaly_intervals") or []
        if not isinstance(intervals, list):
            raise ConfigError(f"{where}: anomaly_intervals must be a list, got {intervals!r}")
        distractor = entry.get("distractor")
        logs[str(rel)] = LogTruth(
            log=str(rel),
            domain=_domain(entry.get("domain"), where),
            scenario=str(entry["scenario"]),
            anomaly_intervals=_sorted_intervals(_interval(iv, where) for iv in intervals),
            success=_bool_or_none(entry.get("success"), where),
            distractor=None if distractor is None else str(distractor),
        )
    return GroundTruth(logs=logs, source=source)


def parse_groundtruth_csv(text: str, source: str = "<csv>") -> GroundTruth:
    """Parse the CSV sidecar: ``log,domain,scenario,start_ns,end_ns,success[,distractor]``.

    One row per anomaly interval; a log without anomalies has one row with
    empty ``start_ns``/``end_ns``. Rows of one log must agree on domain,
    scenario, success and distractor.
    """
    reader = csv.DictReader(text.splitlines())
    need = {"log", "domain", "scenario", "start_ns", "end_ns"}
    missing = need - set(reader.fieldnames or ())
    if missing:
        raise ConfigError(f"{source!r}: CSV header lacks {sorted(missing)}")
    meta: dict[str, tuple[Domain, str, bool | None, str | None]] = {}
    spans: dict[str, list[tuple[int, int]]] = {}
    for lineno, row in enumerate(reader, start=2):
        where = f"{source!r} line {lineno}"
        rel = (row.get("log") or "").strip()
        if not rel:
            raise ConfigError(f"{where}: empty log")
        distractor = (row.get("distractor") or "").strip() or None
        this = (
            _domain((row.get("domain") or "").strip(), where),
            (row.get("scenario") or "").strip(),
            _bool_or_none(row.get("success"), where),
            distractor,
        )
        if not this[1]:
            raise ConfigError(f"{where}: empty scenario")
        if rel in meta and meta[rel] != this:
            raise ConfigError(f"{where}: log {rel!r} disagrees with its earlier rows")
        meta[rel] = this
        start, end = (row.get("start_ns") or "").strip(), (row.get("end_ns") or "").strip()
        if start or end:
            spans.setdefault(rel, []).append(_interval([start, end], where))
    logs = {
        rel: LogTruth(rel, d, s, _sorted_intervals(spans.get(rel, [])), ok, dist)
        for rel, (d, s, ok, dist) in meta.items()
    }
    return GroundTruth(logs=logs, source=source)


def load_groundtruth(path: Path | str) -> GroundTruth:
    """Read a ``.json`` or ``.csv`` ground-truth sidecar."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{str(p)!r}: cannot read ground truth: {err.strerror or err}") from err
    if p.suffix.lower() == ".csv":
        return parse_groundtruth_csv(text, str(p))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{str(p)!r}: ground truth is not valid JSON: {err}") from err
    return parse_groundtruth_json(data, str(p))


# -- the /groundtruth/anomaly topic -------------------------------------------


def scenario_from_name(log: str) -> str:
    """Scenario guessed from a log name: ``drive/anomalous_stop_sign_01.mcap`` -> ``anomalous_stop_sign``."""
    name = PurePosixPath(log).name
    for suffix in (".mcap", ".bag", ".db3"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return re.sub(r"[_-]?\d+$", "", name) or name


def truth_from_topic(
    log: str,
    samples: Iterable[tuple[int, str]],
    outcome: str | None = None,
) -> LogTruth:
    """Build one log's truth from its ``/groundtruth/anomaly`` messages.

    ``samples`` are ``(log_time_ns, json_text)`` pairs of ``{"in_view": bool,
    "kind": str | null}``; a ``stamp_ns`` field in the JSON, when present,
    replaces the log time, and a boolean ``anomaly`` field, when present,
    replaces ``in_view``. Each maximal run of anomalous messages becomes one
    interval from its first to its last message time. ``outcome`` is the JSON
    of ``/episode/outcome`` (``{"success": bool, ...}``), if the log has one.
    The scenario is taken from the log name (trailing digits dropped); the
    domain is manipulation when the kinds or the name are manipulation
    variants, or an outcome exists. An unknown driving name with no anomaly
    in view is marked nominal (``nominal_<name>``).
    """
    points: list[tuple[int, bool, str | None]] = []
    kinds: list[str] = []
    for t_ns, text in samples:
        try:
            msg = json.loads(text)
            in_view = bool(msg["in_view"])
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ConfigError(
                f"{log!r}: bad {GROUNDTRUTH_TOPIC} message at {t_ns} ns: {text[:80]!r}"
            ) from err
        stamp = msg.get("stamp_ns")
        kind = msg.get("kind")
        # an optional "anomaly" field separates "a distractor is in view" from "it is an
        # anomaly" (a neutral distractor is in view but no anomaly)
        anomalous = bool(msg["anomaly"]) if isinstance(msg.get("anomaly"), bool) else in_view
        if kind:
            kinds.append(str(kind))
        points.append((int(stamp) if stamp is not None else int(t_ns), anomalous, kind))
    points.sort(key=lambda p: p[0])
    intervals: list[tuple[int, int]] = []
    run_start: int | None = None
    last = 0
    for t, in_view, _ in points:
        if in_view:
            if run_start is None:
                run_start = t
            last = t
        elif run_start is not None:
            intervals.append((run_start, last))
            run_start = None
    if run_start is not None:
        intervals.append((run_start, last))

    success: bool | None = None
    if outcome is not None:
        try:
            success = _bool_or_none(json.loads(outcome).get("success"), f"{log!r} {OUTCOME_TOPIC}")
        except (json.JSONDecodeError, AttributeError) as err:
            raise ConfigError(f"{log!r}: bad {OUTCOME_TOPIC} message: {outcome[:80]!r}") from err
    scenario = scenario_from_name(log)
    manip_kinds = [k for k in kinds if k in MANIPULATION_SCENARIOS]
    manipulation = scenario in MANIPULATION_SCENARIOS or bool(manip_kinds) or outcome is not None
    if manipulation and scenario not in MANIPULATION_SCENARIOS:
        scenario = manip_kinds[0] if manip_kinds else "baseline"
    known = (*KNOWN_DRIVING, *MANIPULATION_SCENARIOS)
    if (
        not manipulation
        and scenario not in known
        and not intervals
        and not scenario.startswith("nominal")
    ):
        # no anomaly ever in view: a nominal episode (of a paper class if the name ends in one)
        classes = [
            k for k in KNOWN_DRIVING if k.startswith("nominal_") and scenario.endswith(k[8:])
        ]
        scenario = classes[0] if classes else f"nominal_{scenario}"
    return LogTruth(
        log=log,
        domain="manipulation" if manipulation else "driving",
        scenario=scenario,
        anomaly_intervals=tuple(intervals),
        success=success,
        distractor=None,
    )


# -- matching ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LogMatch:
    """Which ground-truth entry each results log uses."""

    matched: Mapping[str, LogTruth]
    unmatched: tuple[str, ...] = ()  # results logs without ground truth
    missing: tuple[str, ...] = ()  # ground-truth logs absent from the results
    by_basename: tuple[str, ...] = field(default=())  # results logs matched by name only


def _stem(name: str) -> str:
    return PurePosixPath(name).name.split(".")[0]


def match_logs(result_logs: Iterable[str], truth: GroundTruth) -> LogMatch:
    """Match results logs to ground truth by relative path, else unique basename, else unique stem.

    The fallbacks only consider ground-truth entries no exact path claimed and
    that no other results log also names: an ambiguous name is never guessed.
    """
    gt = dict(truth.logs)
    logs = sorted(set(result_logs))
    matched: dict[str, LogTruth] = {log: gt[log] for log in logs if log in gt}
    free = [rel for rel in gt if rel not in matched]
    loose: list[str] = []
    for key_of in (lambda p: PurePosixPath(p).name, _stem):
        pending = [log for log in logs if log not in matched]
        cands: dict[str, list[str]] = {}
        for rel in free:
            cands.setdefault(key_of(rel), []).append(rel)
        wanted: dict[str, int] = {}
        for log in pending:
            wanted[key_of(log)] = wanted.get(key_of(log), 0) + 1
        for log in pending:
            hits = cands.get(key_of(log), [])
            if len(hits) == 1 and wanted[key_of(log)] == 1:
                matched[log] = gt[hits[0]]
                free.remove(hits[0])
                loose.append(log)
    unmatched = tuple(log for log in logs if log not in matched)
    return LogMatch(matched, unmatched, tuple(sorted(free)), tuple(sorted(loose)))


__all__ = [
    "GROUNDTRUTH_TOPIC",
    "KNOWN_DRIVING",
    "MANIPULATION_SCENARIOS",
    "OUTCOME_TOPIC",
    "Domain",
    "GroundTruth",
    "LogMatch",
    "LogTruth",
    "load_groundtruth",
    "match_logs",
    "parse_groundtruth_csv",
    "parse_groundtruth_json",
    "scenario_from_name",
    "truth_from_topic",
]
