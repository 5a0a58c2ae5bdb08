"""Verdicts teach the next scan by default: a run's accepted intervals are nominal data.

A scan writing into a run directory that holds accepted verdicts (``reviews.json``) fits
its detectors on the nominal logs plus the frames of those intervals, as ``--accepted
RUN`` does, without being asked (``verdicts=False`` / ``--ignore-verdicts`` turns it
off). The bundles land in ``RUN/models-accepted`` with the key of what they were fitted
on (the accepted intervals and the nominal logs): a rescan whose verdicts did not change
reuses them, one after a new verdict refits once. The scan and the report say so in one
note ("12 accepted intervals from 2 causes are nominal data").
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from pathlib import Path

from logscan.config import ScanConfig

#: Where the bundles fitted with a run's accepted intervals land inside the run directory.
ACCEPTED_MODELS_DIR = "models-accepted"
KEY_FILE = "verdicts-key"


def _causes_of(run_dir: Path, keys: set[str]) -> int:
    """How many of the run's causes the accepted interval ``keys`` belong to."""
    from logscan.causes import load_causes

    try:
        meta = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return len(keys)
    causes = load_causes(meta if isinstance(meta, dict) else {})
    of = {k: c.id for c in causes for k in c.intervals}
    return len({of.get(k, k) for k in keys})


def with_verdicts(
    cfg: ScanConfig, root: Path, run_dir: Path, *, warn: Callable[[str], None]
) -> tuple[ScanConfig, list[str]]:
    """``cfg`` with its detectors fitted on the nominal logs plus ``run_dir``'s accepted
    intervals, and the notes that say so; ``cfg`` itself where the run holds none."""
    from logscan.pipeline.incremental import log_fingerprint
    from logscan.review import accepted_reviews, fit_with_accepted

    run_dir = Path(run_dir)
    accepted = accepted_reviews(run_dir) if (run_dir / "reviews.json").is_file() else []
    if not accepted:
        return cfg, []
    n = len(accepted)
    if cfg.models:
        return cfg, [
            f"{n} accepted interval(s) in {str(run_dir)!r} were not used: the detectors come "
            "from --models bundles; fit with --nominal to learn from them"
        ]
    nominal = Path(cfg.nominal) if cfg.nominal else Path(root) / "nominal"
    if not nominal.is_dir():
        return cfg, [
            f"{n} accepted interval(s) in {str(run_dir)!r} were not used: no nominal logs to "
            f"fit on ({str(nominal)!r}; give --nominal DIR)"
        ]
    from logscan.logs import find_logs

    h = hashlib.sha256()
    for r in accepted:
        h.update(f"{r.key}\0".encode())
    for p in find_logs(nominal):
        h.update(f"{p.relative_to(nominal).as_posix()}\0{log_fingerprint(p)}\0".encode())
    key = h.hexdigest()
    out = run_dir / ACCEPTED_MODELS_DIR
    notes: list[str] = []
    try:
        current = (out / KEY_FILE).read_text(encoding="utf-8").strip() == key
    except OSError:
        current = False
    if not current:
        from logscan._io import atomic_write_text

        (out / KEY_FILE).unlink(missing_ok=True)  # no key vouches for half-written bundles
        fit_with_accepted(cfg, nominal, out, [run_dir], notes=notes, warn=warn)
        atomic_write_text(out / KEY_FILE, key + "\n")
    causes = _causes_of(run_dir, {r.key for r in accepted})
    notes.append(
        f"{n} accepted interval(s) from {causes} cause(s) are nominal data: the detectors are "
        f"fitted on {str(nominal)!r} plus them ({'refitted now' if not current else 'unchanged since the last scan'}; "
        "--ignore-verdicts: not)"
    )
    return dataclasses.replace(cfg, models=str(out)), notes


__all__ = ["ACCEPTED_MODELS_DIR", "with_verdicts"]
