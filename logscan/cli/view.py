"""``logscan view``: open a run's recording in the rerun viewer (analytics off)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from logscan.cli._common import fail, one_line_errors
from logscan.errors import LogscanError


def rerun_binary() -> str:
    """The ``rerun`` executable that ships with rerun-sdk in this environment."""
    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if not found:
        raise LogscanError("the rerun viewer executable was not found (pip install rerun-sdk)")
    return found


def interval_blueprint(rrd: Path, start_ns: int, end_ns: int, out: Path) -> Path:
    """A blueprint whose time panel selects (and loops over) one interval."""
    import rerun.blueprint as rrb

    from logscan.outputs.rerun import default_blueprint

    bp = default_blueprint()
    panel = rrb.TimePanel(
        timeline="ros_time",
        play_state="paused",
        loop_mode="selection",
        time_selection=rrb.components.AbsoluteTimeRange(start_ns, end_ns),
    )
    full = _with_panel(bp, panel)
    full.save("logscan", str(out))
    return out


def _with_panel(bp: Any, panel: Any) -> Any:
    import rerun.blueprint as rrb

    root = getattr(bp, "root_container", None)
    return rrb.Blueprint(root, panel) if root is not None else rrb.Blueprint(panel)


def resolve(target: Path, interval: int | None) -> tuple[Path, tuple[int, int] | None]:
    if target.suffix == ".rrd":
        if interval is not None:
            raise LogscanError("--interval needs a run directory, not a single .rrd")
        return target, None
    from logscan.scan.run import Run

    run = Run.load(target)
    if interval is None:
        rrds = sorted(run.meta.get("rrd", {}).values())
        if not rrds:
            raise LogscanError(f"{str(target)!r}: the run has no recordings")
        return target / rrds[0], None
    rows = run.intervals[run.intervals["id"] == interval]
    if rows.empty:
        raise LogscanError(
            f"{str(target)!r}: no interval {interval} (run has {len(run.intervals)})"
        )
    row = rows.iloc[0]
    rel = run.meta.get("rrd", {}).get(row["log"])
    if not rel:
        raise LogscanError(f"{str(target)!r}: no recording for log {row['log']!r}")
    return target / rel, (int(row["start_ns"]), int(row["end_ns"]))


def view_command(
    target: Annotated[Path, typer.Argument(exists=True, help="A run directory or an .rrd file.")],
    interval: Annotated[int | None, typer.Option(help="Select this interval's time range.")] = None,
    dry_run: Annotated[
        bool, typer.Option(help="Print the viewer command instead of running it.")
    ] = False,
) -> None:
    """Open the rerun viewer on a recording (analytics disabled)."""
    with one_line_errors():
        rrd, window = resolve(target, interval)
        cmd = [rerun_binary(), str(rrd)]
        if window is not None:
            bp = interval_blueprint(rrd, *window, rrd.with_suffix(f".interval{interval}.rbl"))
            cmd.append(str(bp))
        reviews = rrd.with_suffix(".reviews.rrd")  # review state (logscan review), merged
        if reviews.is_file():
            cmd.append(str(reviews))
    env = dict(os.environ, RERUN_ANALYTICS="0", CI=os.environ.get("CI", "1"))
    if dry_run:
        typer.echo(" ".join(cmd))
        return
    try:
        subprocess.run([cmd[0], "analytics", "disable"], env=env, check=False, capture_output=True)
        raise typer.Exit(subprocess.run(cmd, env=env, check=False).returncode)
    except OSError as err:
        raise fail(f"{cmd[0]!r}: cannot start the viewer: {err}") from None


def register(app: typer.Typer) -> None:
    app.command("view")(view_command)
