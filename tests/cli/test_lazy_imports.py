"""Start-up: ``logscan --help``, ``info``, ``frames``, ``export``, ``cache`` stay light.

Each command runs in a fresh interpreter (``python -m logscan.cli``) that reports, at
exit, which heavy modules it imported: the scan package, torch and pandas belong to
``logscan scan``, never to looking at a log.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from logscan.cli import COMMANDS, SUMMARIES, app, load_command

ROOT = Path(__file__).resolve().parents[2]
HEAVY = (
    "torch",
    "transformers",
    "pandas",
    "pyarrow",
    "logscan.pipeline",
    "rerun",
    "logscan.detectors",
)
CAM = "/cam/left/compressed"
#: Stands in the probe's module set for "the command froze the heap before exiting".
FROZE = "<gc frozen>"
#: Stands in the probe's module set for "the process had one OS thread left at exit".
ONE_THREAD = "<one os thread>"
#: On Linux with more than one core, OpenBLAS starts threads of its own when it loads.
SEES_THREADS = os.path.isdir("/proc/self/task") and (os.cpu_count() or 1) > 1
#: A command plugin installed in this environment (the sample generator, with --dev).
PLUGIN = "logscan_samplegen.cli"

_PROBE = """
import atexit, json, runpy, sys
import gc
atexit.register(lambda: print("MODULES " + json.dumps(sorted(sys.modules)), file=sys.stderr))
atexit.register(lambda: print(f"FROZEN {gc.get_freeze_count()}", file=sys.stderr))
atexit.register(lambda: print(f"THREADS {_threads()}", file=sys.stderr))
def _threads():
    import os
    try:
        return len(os.listdir("/proc/self/task"))  # native threads too (OpenBLAS's)
    except OSError:
        return -1
sys.argv = ["logscan", *json.loads(sys.argv[1])]
runpy.run_module("logscan.cli", run_name="__main__", alter_sys=True)
"""


def _env() -> dict[str, str]:
    """This environment with the checkout first on the path and no thread setting that
    OpenBLAS reads (the suite's workers set them)."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    for var in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS"):
        env.pop(var, None)
    return env


def _run(args: list[str], cwd: Path) -> tuple[int, str, set[str]]:
    """Exit code, stdout then stderr, and the imported modules of ``logscan ARGS`` in a
    fresh process."""
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(args)],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    mods = [ln for ln in proc.stderr.splitlines() if ln.startswith("MODULES ")]
    frozen = [ln for ln in proc.stderr.splitlines() if ln.startswith("FROZEN ")]
    assert mods and frozen, proc.stderr
    out = proc.stdout + proc.stderr
    names = set(json.loads(mods[-1][len("MODULES ") :]))
    if int(frozen[-1].split()[1]):
        names.add(FROZE)
    threads = [ln for ln in proc.stderr.splitlines() if ln.startswith("THREADS ")]
    if threads and int(threads[-1].split()[1]) == 1:
        names.add(ONE_THREAD)
    return proc.returncode, out, names


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s ROS 2 MCAP: a 5 Hz JPEG camera on an unusual topic name and a string topic."""
    from mcap_ros2.writer import Writer

    from logscan.logs.typestore import ros2_typestore

    ts = ros2_typestore()
    path = tmp_path_factory.mktemp("lazy") / "tiny.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        img_t = "sensor_msgs/msg/CompressedImage"
        img = w.register_msgdef(img_t, ts.generate_msgdef(img_t, ros_version=2)[0])
        txt = w.register_msgdef("std_msgs/msg/String", "string data")
        for i in range(10):
            t = 1_700_000_000_000_000_000 + i * 200_000_000
            ok, buf = cv2.imencode(".jpg", np.full((24, 32, 3), 20 * i, np.uint8))
            assert ok
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            w.write_message(
                CAM,
                img,
                {
                    "header": {"stamp": stamp, "frame_id": "cam"},
                    "format": "jpeg",
                    "data": buf.tobytes(),
                },
                log_time=t,
                publish_time=t,
            )
            w.write_message("/note", txt, {"data": f"n{i}"}, log_time=t, publish_time=t)
        w.finish()
    return path


def _heavy(mods: set[str]) -> list[str]:
    return [m for m in HEAVY if m in mods]


def test_info_imports_no_heavy_module(small_mcap: Path, tmp_path: Path) -> None:
    code, out, mods = _run(["info", str(small_mcap)], tmp_path)
    assert code == 0, out
    assert CAM in out and "camera" in out  # it did read the log
    assert _heavy(mods) == []
    assert "logscan.cli.info" in mods and "logscan.cli.scan" not in mods
    assert "cv2" not in mods and "logscan.logs.images" not in mods  # no frame is decoded
    assert PLUGIN not in mods  # a core command looks for no plugin
    assert FROZE in mods  # nothing left to finalise: the exit skips its last collection
    if SEES_THREADS:
        assert ONE_THREAD in mods  # no OpenBLAS thread: info does no linear algebra


def test_help_imports_no_command_module(tmp_path: Path) -> None:
    code, out, mods = _run(["--help"], tmp_path)
    assert code == 0
    for name in COMMANDS:
        assert name in out
    assert _heavy(mods) == []
    assert not {m for m in mods if m.startswith("logscan.cli.") and m != "logscan.cli._common"}
    assert "numpy" not in mods and "logscan.logs" not in mods
    if importlib.util.find_spec("logscan_samplegen") is not None:
        assert PLUGIN in mods  # the listing names the plugins' commands too


def test_frames_export_cache_stay_light(small_mcap: Path, tmp_path: Path) -> None:
    code, out, mods = _run(["frames", str(small_mcap), "--out", str(tmp_path / "f")], tmp_path)
    assert code == 0, out
    written = len(list((tmp_path / "f").rglob("*.jpg")))
    assert written >= 4 and f"wrote {written} images" in out  # 2 Hz over 1.8 s
    assert _heavy(mods) == [] and FROZE in mods and PLUGIN not in mods
    if SEES_THREADS:  # numpy's and OpenCV's OpenBLAS started no thread to spin
        assert ONE_THREAD in mods
    assert not [m for m in mods if m.startswith("rosbags")]  # CompressedImage: cdr_image
    for args in (["export", "--help"], ["cache", "stats", "--cache", str(tmp_path / "c.sqlite")]):
        code, out, mods = _run(args, tmp_path)
        assert code == 0, (args, out)
        assert _heavy(mods) == [], args


@pytest.mark.skipif(not SEES_THREADS, reason="needs /proc and more than one core")
def test_the_probe_sees_openblas_threads() -> None:
    """Without the setting, loading numpy and OpenCV leaves threads beside the main one."""
    code = "import os, cv2, numpy; print(len(os.listdir('/proc/self/task')))"
    proc = subprocess.run(
        [sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True
    )
    assert int(proc.stdout) > 1


def test_scan_does_load_the_scan_package(tmp_path: Path) -> None:
    """The probe can see a heavy import: ``scan --help`` loads the scan command's module."""
    code, _, mods = _run(["scan", "--help"], tmp_path)
    assert code == 0
    assert "logscan.cli.scan" in mods
    assert FROZE not in mods  # a scan's process ends the ordinary way


@pytest.mark.parametrize("name", COMMANDS)
def test_listing_summary_is_the_commands_own_help(name: str) -> None:
    command = load_command(name)
    assert command is not None
    own = " ".join((command.help or "").split("\n\n")[0].split())
    assert SUMMARIES[name] == own


def test_every_core_command_runs_through_the_lazy_group(tmp_path: Path) -> None:
    for name in COMMANDS:
        out = CliRunner().invoke(app, [name, "--help"])
        assert out.exit_code == 0, (name, out.output)
    out = CliRunner().invoke(app, ["cache", "stats", "--cache", str(tmp_path / "none.sqlite")])
    assert out.exit_code == 0 and "no cache at" in out.output
    out = CliRunner().invoke(app, ["no-such-command"])
    assert out.exit_code == 2 and "No such command" in out.output


def test_warm_rescan_imports_no_model_decoder_or_reader(small_mcap: Path, tmp_path: Path) -> None:
    """A rescan that reuses every log opens none, so it loads no reader, decoder or model."""
    tree = tmp_path / "tree"
    tree.mkdir()
    (tree / small_mcap.name).write_bytes(small_mcap.read_bytes())
    args = ["scan", str(tree), "--out", str(tmp_path / "run"), "--llm", "none"]
    args += ["--cache", str(tmp_path / "cache.sqlite")]
    code, out, cold = _run(args, tmp_path)
    assert code == 0, out
    assert "cv2" in cold and "logscan.logs.mcap_reader" in cold  # the probe sees them
    assert "pandas" in cold and "report are kept" not in out
    code, out, warm = _run(args, tmp_path)
    assert code == 0, out
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["incremental"]["logs_reused"] == 1 and meta["incremental"]["outputs_kept"]
    assert "its tables and report are kept as they are" in " ".join(out.split())  # one note
    heavy = ("torch", "transformers", "cv2", "rerun", "rosbags", "logscan.logs.mcap_reader")
    for name in (*heavy, "pandas", "numpy"):  # the run's tables and report are kept
        assert name not in warm, name
