"""Benchmark: logscan's 2 Hz camera sampling (with image decode) against naive and floor.

Generates a camera log (default 60 s, 30 Hz, 640x480 JPEG) as MCAP with zstd
chunks, MCAP with uncompressed chunks, a ROS 1 bag and a ROS 2 db3 bag, then
times, per log, with a warm page cache:

* logscan: ``open_log`` + ``sample_frames(rate=2)`` including JPEG decode to RGB;
* naive: rosbags ``AnyReader`` deserialising and ``cv2.imdecode``-ing every frame;
* floor: decoding only the sampled JPEGs (to RGB) from bytes already in memory.

It prints both ratios per log (targets: >= 10x faster than naive, <= 1.5x the
floor) and the peak RSS of a fresh process that runs the logscan sampling.

``--whole-process`` times what a user runs instead, each in a fresh process (start-up
and imports included): ``logscan frames LOG --rate 2 --out DIR`` against the naive
reader as a script (``python -c``: rosbags, deserialise and decode every frame), on
the MCAP (zstd) and ROS 1 bag logs; target >= 10x (issue 13 asks for a 120 s log:
``--whole-process --seconds 120``).

    python bench/ingest.py [--seconds 60] [--workdir DIR] [--keep] [--whole-process]
"""

from __future__ import annotations

import argparse
import functools
import multiprocessing as mp
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer

from logscan.logs import open_log, sample_frames, select_sample_indices
from logscan.logs.typestore import ros1_typestore, ros2_typestore

TOPIC = "/camera/front/image/compressed"
TYPE = "sensor_msgs/msg/CompressedImage"
T0 = 1_700_000_000_000_000_000


def make_jpegs(
    seconds: float, hz: float, w: int, h: int, quality: int
) -> tuple[list[int], list[bytes]]:
    """A moving synthetic street-like scene with sensor noise, JPEG-encoded per frame."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.dstack([(xx * 255 // w), (yy * 255 // h), ((xx + yy) * 127 // (w + h)) + 64]).astype(
        np.uint8
    )
    noise = rng.integers(-12, 13, size=(8, h, w, 3), dtype=np.int16)
    times, blobs = [], []
    n = round(seconds * hz)
    for i in range(n):
        img = base.copy()
        x = (i * 7) % (w - 120)
        cv2.rectangle(img, (x, h // 3), (x + 120, h // 3 + 90), (30, 30, 200), -1)
        cv2.circle(img, (w - x - 40, 2 * h // 3), 35, (20, 200, 240), -1)
        cv2.putText(img, f"frame {i}", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 2)
        img = np.clip(img.astype(np.int16) + noise[i % 8], 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        assert ok
        times.append(T0 + round(i * 1e9 / hz))
        blobs.append(buf.tobytes())
    return times, blobs


def _msg(ts: object, t: int, blob: bytes, ros1: bool = False) -> object:
    types = ts.types  # type: ignore[attr-defined]
    stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    extra = {"seq": 0} if ros1 else {}
    hdr = types["std_msgs/msg/Header"](stamp=stamp, frame_id="front", **extra)
    return types[TYPE](header=hdr, format="jpeg", data=np.frombuffer(blob, np.uint8))


def write_logs(work: Path, times: list[int], blobs: list[bytes]) -> dict[str, Path]:
    ts2, ts1 = ros2_typestore(), ros1_typestore()
    cdr = [
        bytes(ts2.serialize_cdr(_msg(ts2, t, b), TYPE)) for t, b in zip(times, blobs, strict=True)
    ]
    out: dict[str, Path] = {}
    for name, comp in (("mcap-zstd", CompressionType.ZSTD), ("mcap-none", CompressionType.NONE)):
        path = work / f"{name}.mcap"
        with open(path, "wb") as fh:
            w = McapWriter(fh, compression=comp)
            w.start(profile="ros2", library="bench")
            sid = w.register_schema(
                TYPE, "ros2msg", ts2.generate_msgdef(TYPE, ros_version=2)[0].encode()
            )
            cid = w.register_channel(TOPIC, "cdr", sid)
            for t, data in zip(times, cdr, strict=True):
                w.add_message(cid, t, data, t)
            w.finish()
        out[name] = path
    bag = work / "ros1.bag"
    with Bag1Writer(bag) as w1:
        c1 = w1.add_connection(TOPIC, TYPE, typestore=ts1)
        for t, b in zip(times, blobs, strict=True):
            w1.write(c1, t, ts1.serialize_ros1(_msg(ts1, t, b, ros1=True), TYPE))
    out["ros1-bag"] = bag
    folder = work / "ros2-db3"
    with Bag2Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as w2:
        c2 = w2.add_connection(TOPIC, TYPE, typestore=ts2)
        for t, data in zip(times, cdr, strict=True):
            w2.write(c2, t, data)
    out["ros2-db3"] = folder
    return out


def run_logscan(path: Path) -> int:
    with open_log(path) as log:
        return sum(1 for _ in sample_frames(log, TOPIC, 2.0))


def run_naive(path: Path) -> int:
    n = 0
    with AnyReader([path], default_typestore=ros2_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == TOPIC]
        for conn, _, raw in reader.messages(conns):
            msg = reader.deserialize(raw, conn.msgtype)
            img = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)  # type: ignore[attr-defined]
            assert img is not None
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            n += 1
    return n


def make_mcap_windows(times: list[int]) -> Callable[[Path], int]:
    """2 Hz through mcap's own reader: one time-window read per grid slot, nearest message kept."""
    period = 500_000_000
    slots = range((times[-1] - times[0] + period // 2) // period + 1)
    bounds = [(times[0] + k * period - period // 2, times[0] + k * period) for k in slots]
    ts = ros2_typestore()

    def run(path: Path) -> int:
        n = 0
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            for lo, g in bounds:
                best = None
                for _, _, m in reader.iter_messages(
                    [TOPIC], starting_at=lo, ending_before=lo + period
                ):
                    if best is None or abs(m.log_time - g) < abs(best.log_time - g):
                        best = m
                if best is not None:
                    msg = ts.deserialize_cdr(best.data, TYPE)
                    img = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)  # type: ignore[attr-defined]
                    assert img is not None
                    cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
                    n += 1
        return n

    return run


def make_floor(blobs: list[bytes], times: list[int]) -> Callable[[], int]:
    chosen = [np.frombuffer(blobs[i], np.uint8) for i in select_sample_indices(times, 2.0)]

    def floor() -> int:
        for buf in chosen:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            assert img is not None
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        return len(chosen)

    return floor


def best_of(fn: Callable[[], int], repeats: int) -> tuple[float, float, int]:
    """Best wall time and best CPU time (s) of ``repeats`` runs, and the run's count.

    CPU time (``time.process_time``) is what the ratios use: on a shared machine
    wall time mostly measures the neighbours.
    """
    walls, cpus, n = [], [], 0
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        n = fn()
        cpus.append(time.process_time() - c)
        walls.append(time.perf_counter() - t)
    return min(walls), min(cpus), n


def _vm_hwm_mib() -> float:
    """Peak RSS of this process (VmHWM: reset by exec, unlike ``ru_maxrss``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child_peak(path: str, q: mp.Queue[tuple[int, float, float]]) -> None:
    before = _vm_hwm_mib()
    n = run_logscan(Path(path))
    q.put((n, before, _vm_hwm_mib()))


def peak_rss_mib(path: Path) -> tuple[float, float]:
    """Peak RSS (MiB) of a fresh process after its imports, and after sampling ``path``."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_child_peak, args=(str(path), q))
    p.start()
    _, before, after = q.get()
    p.join()
    return before, after


NAIVE_SCRIPT = """
import sys, cv2, numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
n = 0
with AnyReader([__import__("pathlib").Path(sys.argv[1])],
               default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
    conns = [c for c in reader.connections if c.topic == sys.argv[2]]
    for conn, _, raw in reader.messages(conns):
        msg = reader.deserialize(raw, conn.msgtype)
        img = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)
        cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        n += 1
print(n)
"""


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _process(cmd: list[str], repeats: int) -> tuple[float, float, str]:
    """Best wall and best CPU seconds of ``repeats`` runs of ``cmd``, and its last stdout."""
    import subprocess

    walls, cpus, out = [], [], ""
    for _ in range(repeats):
        c, t = _children_cpu(), time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        walls.append(time.perf_counter() - t)
        cpus.append(_children_cpu() - c)
        out = proc.stdout
    return min(walls), min(cpus), out


def whole_process(logs: dict[str, Path], work: Path, n_frames: int, repeats: int) -> bool:
    """``logscan frames --rate 2`` vs the naive reader script, each a fresh process."""
    print(
        f"whole process, best of {repeats}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    print(f"{'log':<10} {'logscan s':>10} {'naive s':>9} {'wall ratio':>11} {'cpu ratio':>10}")
    ok = True
    for name in ("mcap-zstd", "ros1-bag"):
        path, out = logs[name], work / f"frames-{name}"
        ls_w, ls_c, ls_out = _process(
            [
                sys.executable,
                "-m",
                "logscan.cli",
                "frames",
                str(path),
                "--rate",
                "2",
                "--out",
                str(out),
            ],
            repeats,
        )
        nv_w, nv_c, nv_out = _process(
            [sys.executable, "-c", NAIVE_SCRIPT, str(path), TOPIC], repeats
        )
        if int(nv_out.split()[-1]) != n_frames or "frames of" not in ls_out:
            print(f"{name}: unexpected output: logscan {ls_out!r}, naive {nv_out!r}")
            ok = False
        ok &= nv_w / ls_w >= 10
        print(f"{name:<10} {ls_w:>10.2f} {nv_w:>9.2f} {nv_w / ls_w:>10.1f}x {nv_c / ls_c:>9.1f}x")
    print("target: >= 10x faster than the naive reader, wall:", "met" if ok else "NOT met")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--hz", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--quality", type=int, default=90)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the generated logs")
    ap.add_argument(
        "--whole-process",
        action="store_true",
        help="time `logscan frames` and the naive reader as whole processes instead",
    )
    args = ap.parse_args(argv)
    work = args.workdir or Path(tempfile.mkdtemp(prefix="logscan-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    times, blobs = make_jpegs(args.seconds, args.hz, args.width, args.height, args.quality)
    logs = write_logs(work, times, blobs)
    # The logs a user reads were written long ago: put these on disk now, so that the first
    # fsync of an exported frame does not wait for the kernel to write 288 MB of fresh logs
    # (ext4 orders a journal commit after the data written before it).
    os.sync()
    mb = sum(len(b) for b in blobs) / 1e6
    print(
        f"generated {len(blobs)} frames ({mb:.0f} MB JPEG, {mb / len(blobs) * 1000:.0f} kB each) "
        f"in {time.perf_counter() - t:.1f} s -> {work}"
    )
    if args.whole_process:
        ok = whole_process(logs, work, len(blobs), max(1, min(args.repeats, 3)))
        if not args.keep and args.workdir is None:
            shutil.rmtree(work)
        return 0 if ok else 1
    floor = make_floor(blobs, times)
    _, _, n_floor = best_of(floor, 1)
    print(
        f"floor: decode the {n_floor} sampled JPEGs (to RGB) from bytes in memory; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs\n"
    )
    print(
        f"{'log':<10} {'size MB':>8} {'logscan ms':>11} {'floor ms':>9} {'naive ms':>9} "
        f"{'vs naive':>9} {'vs floor':>9} {'wall ms':>8} {'peak RSS MiB':>13}"
    )
    ok = True
    windows = make_mcap_windows(times)
    notes: list[str] = []
    for name, path in logs.items():
        size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.rglob("*"))) / 1e6
        run_logscan(path)  # warm the page cache and imports
        # interleave logscan and floor runs so that both see the same machine load
        ls_w, ls_s, fl_s, n = float("inf"), float("inf"), float("inf"), 0
        for _ in range(args.repeats):
            w, c, n = best_of(functools.partial(run_logscan, path), 1)
            ls_w, ls_s = min(ls_w, w), min(ls_s, c)
            fl_s = min(fl_s, best_of(floor, 1)[1])
        _, nv_s, n_all = best_of(functools.partial(run_naive, path), 1)
        if n != n_floor or n_all != len(blobs):
            print(f"{name}: frame count mismatch: logscan {n}, floor {n_floor}, naive {n_all}")
            ok = False
        before, after = peak_rss_mib(path)
        vs_naive, vs_floor = nv_s / ls_s, ls_s / fl_s
        ok &= vs_naive >= 10 and vs_floor <= 1.5
        if name.startswith("mcap"):
            _, mc_s, n_mc = best_of(functools.partial(windows, path), 2)
            notes.append(
                f"{name}: mcap's own time-window reads (2 Hz, with decode): {mc_s * 1000:.1f} ms "
                f"CPU = {mc_s / ls_s:.1f}x logscan ({n_mc} frames)"
            )
        print(
            f"{name:<10} {size:>8.0f} {ls_s * 1000:>11.1f} {fl_s * 1000:>9.1f} {nv_s * 1000:>9.1f} {vs_naive:>8.1f}x "
            f"{vs_floor:>8.2f}x {ls_w * 1000:>8.1f} {after:>8.0f} (+{after - before:.0f})"
        )
    print("\n" + "\n".join(notes))
    print("ms = best CPU time; peak RSS = fresh process after imports (+ growth while sampling)")
    print("targets: >= 10x faster than naive, <= 1.5x the floor:", "met" if ok else "NOT met")
    print(f"statistics: median JPEG {statistics.median(len(b) for b in blobs) / 1000:.0f} kB")
    if not args.keep and args.workdir is None:
        shutil.rmtree(work)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
