"""``logscan eval`` as a library: load a run, find its ground truth, evaluate, write the outputs.

The rest of :mod:`logscan.evaluate` is pure (tables in, numbers out); this
module is the one that touches run directories and, for ground truth logged on
``/groundtruth/anomaly``, the logs themselves (imported lazily). The CLI
(``logscan eval``) only parses options and prints; one-line warnings go to
``warn`` (the CLI passes its own).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from fnmatch import fnmatch
from pathlib import Path, PurePosixPath
from typing import Any

import pandas as pd

from logscan._io import atomic_write_text
from logscan.errors import ConfigError, LogscanError
from logscan.evaluate.groundtruth import (
    GROUNDTRUTH_TOPIC,
    OUTCOME_TOPIC,
    GroundTruth,
    LogTruth,
    load_groundtruth,
    truth_from_topic,
)
from logscan.evaluate.render import render_eval_html, render_eval_page
from logscan.evaluate.result import EvalResult, evaluate

log = logging.getLogger("logscan")


def load_run(run_dir: Path) -> tuple[pd.DataFrame, dict[str, Any], pd.DataFrame]:
    """``results.parquet``, ``run.json`` and (possibly empty) ``intervals.parquet`` of a run."""
    results_path, meta_path = run_dir / "results.parquet", run_dir / "run.json"
    if not results_path.is_file():
        raise ConfigError(f"{str(run_dir)!r}: not a logscan run directory (no results.parquet)")
    try:
        results = pd.read_parquet(results_path)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{str(results_path)!r}: cannot read results: {err}") from err
    meta: dict[str, Any] = {}
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise ConfigError(f"{str(meta_path)!r}: cannot read run metadata: {err}") from err
    intervals_path = run_dir / "intervals.parquet"
    intervals = pd.read_parquet(intervals_path) if intervals_path.is_file() else pd.DataFrame()
    return results, meta, intervals


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "__dict__") and not isinstance(value, type):
        return {k: _plain(v) for k, v in vars(value).items() if not k.startswith("_")}
    return value


def message_text(data: Any) -> str:
    """The JSON text of a ground-truth / outcome message, whatever its encoding.

    ``std_msgs/String`` (ROS 1/2) carries it in ``.data``; a JSON-encoded MCAP
    channel decodes to the object itself, which is dumped back to JSON.
    """
    if isinstance(data, str):
        return data
    inner = getattr(data, "data", None)
    if isinstance(inner, str):
        return inner
    return json.dumps(_plain(data))


def truth_from_logs(
    root: Path, logs: Iterable[str], *, warn: Callable[[str], None] = log.warning
) -> GroundTruth:
    """Read ``/groundtruth/anomaly`` (and ``/episode/outcome``) from each log under ``root``."""
    from logscan.logs import open_log  # only here does the evaluate package read logs

    found: dict[str, LogTruth] = {}
    for rel in sorted(set(logs)):
        samples: list[tuple[int, str]] = []
        outcome: str | None = None
        try:
            with open_log(root / rel) as reader:
                names = {t.name for t in reader.info.topics}
                if GROUNDTRUTH_TOPIC not in names:
                    continue
                wanted = [GROUNDTRUTH_TOPIC] + ([OUTCOME_TOPIC] if OUTCOME_TOPIC in names else [])
                for msg in reader.messages(topics=wanted):
                    text = message_text(msg.data)
                    if msg.topic == GROUNDTRUTH_TOPIC:
                        samples.append((int(msg.log_time_ns), text))
                    else:
                        outcome = text
        except LogscanError as err:  # one unreadable log leaves only that log without truth
            warn(f"no ground truth from {rel!r}: {err}")
            continue
        found[rel] = truth_from_topic(rel, samples, outcome)
    if not found:
        raise ConfigError(
            f"{str(root)!r}: no ground truth: no groundtruth.json there and no log has "
            f"{GROUNDTRUTH_TOPIC}; pass --groundtruth FILE"
        )
    return GroundTruth(logs=found, source=f"topic {GROUNDTRUTH_TOPIC}")


def resolve_groundtruth(
    run_dir: Path,
    meta: dict[str, Any],
    results: pd.DataFrame,
    groundtruth: Path | None,
    *,
    warn: Callable[[str], None] = log.warning,
) -> GroundTruth:
    """``--groundtruth``, else ``<root>/groundtruth.json``, else the logs' ground-truth topic."""
    if groundtruth is not None:
        return load_groundtruth(groundtruth)
    if "root" not in meta:
        raise ConfigError(
            f"{str(run_dir)!r}: run.json names no scanned root; pass --groundtruth FILE"
        )
    root = Path(meta["root"])
    sidecar = root / "groundtruth.json"
    if sidecar.is_file():
        return load_groundtruth(sidecar)
    if not root.is_dir():
        raise ConfigError(f"{str(root)!r}: scanned root is gone; pass --groundtruth FILE")
    return truth_from_logs(root, results["log"].astype(str).unique(), warn=warn)


def write_eval_outputs(
    run_dir: Path,
    result: EvalResult,
    results: pd.DataFrame,
    meta: dict[str, Any],
    intervals: pd.DataFrame,
    *,
    warn: Callable[[str], None] = log.warning,
) -> list[Path]:
    """Write ``eval.json`` and ``eval.html``; refresh the run report if its writer works."""
    written = [run_dir / "eval.json", run_dir / "eval.html"]
    atomic_write_text(written[0], json.dumps(result.to_json(), indent=2, allow_nan=False) + "\n")
    atomic_write_text(written[1], render_eval_page(result, f"logscan evaluation: {run_dir.name}"))
    try:
        from logscan.outputs.html import write_report

        index = write_report(
            run_dir,
            results,
            intervals,
            meta,
            extra_sections=[("Evaluation", render_eval_html(result))],
        )
        if index is not None:
            written.append(Path(index))
    except Exception as err:  # the report is a bonus: eval.json / eval.html already stand
        warn(f"{str(run_dir)!r}: HTML report not refreshed: {type(err).__name__}: {err}")
    return written


def excluded(log: str, patterns: Sequence[str]) -> bool:
    """Whether a log path matches any ``--exclude`` glob (on the path or its basename)."""
    return any(fnmatch(log, p) or fnmatch(PurePosixPath(log).name, p) for p in patterns)


def run_eval(
    run_dir: Path,
    groundtruth: Path | None = None,
    exclude: Sequence[str] = (),
    *,
    warn: Callable[[str], None] = log.warning,
    reviews: bool = False,
) -> tuple[EvalResult, list[Path]]:
    """Evaluate one run directory end to end; return the result and the files written.

    Logs matching an ``exclude`` glob (e.g. the nominal logs the detectors were
    fitted on) are dropped from both the results and the ground truth. With
    ``reviews``, the logs without labels take their ground truth from the run's
    review verdicts (:mod:`logscan.evaluate.reviewed`).
    """
    results, meta, intervals = load_run(run_dir)
    if exclude:
        results = results[~results["log"].astype(str).map(lambda x: excluded(x, exclude))]
    if reviews:
        from logscan.evaluate.reviewed import truth_from_reviews, with_reviews

        try:
            labels: GroundTruth | None = resolve_groundtruth(
                run_dir, meta, results, groundtruth, warn=warn
            )
        except ConfigError:
            if groundtruth is not None:
                raise
            labels = None  # no labels at all: the reviews are the whole ground truth
        truth = with_reviews(labels, truth_from_reviews(run_dir, meta, intervals, warn=warn))
    else:
        truth = resolve_groundtruth(run_dir, meta, results, groundtruth, warn=warn)
    if exclude:
        kept = {k: v for k, v in truth.logs.items() if not excluded(k, exclude)}
        truth = GroundTruth(logs=kept, source=truth.source)
    result = evaluate(results, truth, run=str(run_dir))
    if not result.match.matched:
        raise ConfigError(
            f"{truth.source!r}: ground truth matches none of the {results['log'].nunique()} "
            "scanned logs (by path or basename)"
        )
    return result, write_eval_outputs(run_dir, result, results, meta, intervals, warn=warn)


__all__ = [
    "excluded",
    "load_run",
    "message_text",
    "resolve_groundtruth",
    "run_eval",
    "truth_from_logs",
    "write_eval_outputs",
]
