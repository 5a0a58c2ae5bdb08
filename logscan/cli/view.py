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

    from logscan.outputs.blueprint import default_blueprint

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
    from logscan.pipeline.run import Run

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


def viewer_command(
    rrd: Path,
    extra: list[str],
    *,
    web: bool = False,
    bind: str = "127.0.0.1",
    web_port: int = 9090,
    grpc_port: int = 9876,
) -> list[str]:
    """The rerun command line: the native viewer, or (``web``) rerun's web viewer served over
    HTTP on ``bind:web_port`` with the recording on a gRPC server at ``bind:grpc_port``."""
    cmd = [rerun_binary()]
    if web:
        cmd += ["--serve-web", "--bind", bind, "--web-viewer-port", str(web_port)]
        cmd += ["--port", str(grpc_port)]
    return [*cmd, str(rrd), *extra]


def web_url(bind: str, web_port: int, grpc_port: int) -> str:
    """The page to open: the web viewer, told where the recording's gRPC server is."""
    from urllib.parse import quote

    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    return f"http://{host}:{web_port}/?url=" + quote(
        f"rerun+http://{host}:{grpc_port}/proxy", safe=""
    )


def has_display() -> bool:
    """Whether a native viewer window can open (X11 or Wayland on Linux; assumed elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view_command(
    target: Annotated[Path, typer.Argument(exists=True, help="A run directory or an .rrd file.")],
    interval: Annotated[int | None, typer.Option(help="Select this interval's time range.")] = None,
    dry_run: Annotated[
        bool, typer.Option(help="Print the viewer command instead of running it.")
    ] = False,
    web: Annotated[
        bool,
        typer.Option(
            "--web",
            help="Serve rerun's web viewer over HTTP instead of opening a window "
            "(for a machine without a display; forward the two ports over SSH).",
        ),
    ] = False,
    bind: Annotated[str, typer.Option(help="--web: the address to listen on.")] = "127.0.0.1",
    web_port: Annotated[int, typer.Option(help="--web: the web viewer's HTTP port.")] = 9090,
    grpc_port: Annotated[
        int, typer.Option(help="--web: the port the recording is served from (gRPC).")
    ] = 9876,
) -> None:
    """Open the rerun viewer on a recording (analytics disabled)."""
    with one_line_errors():
        rrd, window = resolve(target, interval)
        extra: list[str] = []
        if window is not None:
            bp = interval_blueprint(rrd, *window, rrd.with_suffix(f".interval{interval}.rbl"))
            extra.append(str(bp))
        reviews = rrd.with_suffix(".reviews.rrd")  # review state (logscan review), merged
        if reviews.is_file():
            extra.append(str(reviews))
        cmd = viewer_command(rrd, extra, web=web, bind=bind, web_port=web_port, grpc_port=grpc_port)
    env = dict(os.environ, RERUN_ANALYTICS="0", CI=os.environ.get("CI", "1"))
    if dry_run:
        typer.echo(" ".join(cmd))
        return
    if not web and not has_display():
        raise fail(
            f"{str(target)!r}: no display here (DISPLAY and WAYLAND_DISPLAY are unset): "
            f"use `logscan view --web {target}` to serve the viewer over HTTP"
        )
    try:
        subprocess.run([cmd[0], "analytics", "disable"], env=env, check=False, capture_output=True)
        if web:
            typer.echo(
                f"logscan view: serving {rrd.name} at {web_url(bind, web_port, grpc_port)} "
                f"(over SSH: ssh -L {web_port}:127.0.0.1:{web_port} "
                f"-L {grpc_port}:127.0.0.1:{grpc_port} HOST); Ctrl-C stops",
                err=True,
            )
        raise typer.Exit(subprocess.run(cmd, env=env, check=False).returncode)
    except OSError as err:
        raise fail(f"{cmd[0]!r}: cannot start the viewer: {err}") from None


def register(app: typer.Typer) -> None:
    app.command("view")(view_command)
