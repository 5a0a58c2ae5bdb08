"""Benchmark: 2 Hz sampling of an H.264 camera against a naive decoder and the floor.

Encodes a moving synthetic scene (default 120 s, 640x480, 30 Hz) with PyAV's libx264 at
two keyframe intervals (GOP 1 s and 2 s, no B-frames), writes each as a ROS 2 MCAP of
``foxglove_msgs/msg/CompressedVideo`` (uncompressed 1 MiB chunks, as camera recorders
write them), then per log, with a warm page cache:

* logscan: ``open_log`` + ``sample_frames(rate=2)`` (read, decode, RGB) -- the decode
  work of a scan;
* naive: mcap's reader and one PyAV decoder over every message, the 2 Hz frames picked
  (and converted to RGB) afterwards;
* floor: exactly the packets the grid needs, from each sampled frame's keyframe to the
  last sampled frame of its GOP, decoded from bytes already in memory.

It prints both ratios (targets: within 1.25x of the floor, >= 1.7x the naive peer at
GOP 1 s) and packets decoded per sampled frame; then, each in a fresh process (start-up
and imports included), ``logscan frames LOG --rate 2 --out DIR`` against the naive
reader as a script writing the same JPEGs.

    python bench/video.py [--seconds 120] [--workdir DIR] [--keep] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs import open_log, sample_frames, select_sample_indices
from logscan.logs.sampling import SampleStats
from logscan.logs.typestore import ros2_typestore

TOPIC = "/camera/front/video"
TYPE = "foxglove_msgs/msg/CompressedVideo"
T0 = 1_700_000_000_000_000_000
W, H, HZ = 640, 480, 30


def encode(seconds: float, gop: int) -> tuple[list[int], list[bytes], list[bool]]:
    """A driving-like scene as H.264 packets, one per frame, at a camera's bitrate.

    A textured road scene pans 2 px a frame (a moving camera), two objects move across
    it and sensor noise is fresh every frame; libx264 ``veryfast`` capped at 3 Mbit/s
    with a 0.1 s rate buffer (a low-latency camera encoder's near-constant rate: a
    keyframe is ~25x a P-frame, not ~100x as unconstrained x264 makes it), a fixed GOP,
    no B-frames, Annex B with SPS/PPS repeated before each keyframe.
    """
    rng = np.random.default_rng(0)
    pan = 2
    span = W + pan * round(seconds * HZ) + 1
    yy, xx = np.mgrid[0:H, 0:span]
    texture = rng.integers(0, 40, size=(H, span), dtype=np.int16)
    world = np.dstack([xx * 255 // span, (yy * 255 // H), ((xx // 16 + yy // 16) % 2) * 60 + 64])
    world = np.clip(world + texture[:, :, None], 0, 255).astype(np.uint8)
    cc: Any = av.CodecContext.create("libx264", "w")
    cc.width, cc.height, cc.pix_fmt = W, H, "yuv420p"
    cc.time_base, cc.framerate, cc.gop_size, cc.max_b_frames = Fraction(1, HZ), HZ, gop, 0
    cc.bit_rate = 3_000_000
    cc.options = {
        "preset": "veryfast",
        "tune": "zerolatency",
        "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0:repeat-headers=1"
        ":vbv-maxrate=3000:vbv-bufsize=300",  # low-latency constant rate, as camera encoders
    }
    packets, keys = [], []
    n = round(seconds * HZ)
    for i in range(n):
        img = np.ascontiguousarray(world[:, i * pan : i * pan + W])
        x = (i * 7) % (W - 120)
        cv2.rectangle(img, (x, H // 3), (x + 120, H // 3 + 90), (30, 30, 200), -1)
        cv2.circle(img, (W - x - 40, 2 * H // 3), 35, (20, 200, 240), -1)
        cv2.putText(img, f"frame {i}", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 2)
        noise = rng.integers(-6, 7, size=(H, W, 1), dtype=np.int16)  # fresh each frame
        img = np.clip(img.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        frame = av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p")
        frame.pts = i
        for p in cc.encode(frame):
            packets.append(bytes(p))
            keys.append(bool(p.is_keyframe))
    for p in cc.encode(None):
        packets.append(bytes(p))
        keys.append(bool(p.is_keyframe))
    times = [T0 + round(i * 1e9 / HZ) for i in range(len(packets))]
    return times, packets, keys


def write_mcap(path: Path, times: list[int], packets: list[bytes]) -> Path:
    ts = ros2_typestore()
    cls, stamp = ts.types[TYPE], ts.types["builtin_interfaces/msg/Time"]
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(TYPE, "ros2msg", ts.generate_msgdef(TYPE, ros_version=2)[0].encode())  # fmt: skip
        cid = w.register_channel(TOPIC, "cdr", sid)
        for t, data in zip(times, packets, strict=True):
            msg = cls(
                timestamp=stamp(sec=t // 10**9, nanosec=t % 10**9),
                frame_id="front",
                data=np.frombuffer(data, np.uint8),
                format="h264",
            )
            w.add_message(cid, t, bytes(ts.serialize_cdr(msg, TYPE)), t)
        w.finish()
    return path


def run_logscan(path: Path) -> tuple[int, int]:
    st = SampleStats()
    with open_log(path) as log:
        n = sum(1 for _ in sample_frames(log, TOPIC, 2.0, stats=st))
    return n, st.packets_decoded


def run_naive(path: Path) -> tuple[int, int]:
    """Every message read and decoded in order; the 2 Hz frames picked afterwards."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        msgs = [(m.log_time, bytes(d.data)) for _, _, m, d in reader.iter_decoded_messages([TOPIC])]
    chosen = {int(i) for i in select_sample_indices(np.array([t for t, _ in msgs]), 2.0)}
    cc: Any = av.CodecContext.create("h264", "r")
    n = 0
    for i, (_, data) in enumerate(msgs):
        p = av.Packet(data)
        p.pts = i
        for f in cc.decode(p):
            if int(f.pts) in chosen:
                f.to_ndarray(format="rgb24")
                n += 1
    return n, len(msgs)


def floor_plan(times: list[int], keys: list[bool]) -> list[tuple[int, int, list[int]]]:
    """Per GOP with a sampled frame: its keyframe, its last sampled frame, the sampled ones."""
    sel = [int(i) for i in select_sample_indices(np.array(times), 2.0)]
    key_at = np.maximum.accumulate(np.where(np.array(keys), np.arange(len(keys)), -1))
    runs: dict[int, list[int]] = {}
    for s in sel:
        runs.setdefault(int(key_at[s]), []).append(s)
    return [(k, v[-1], v) for k, v in runs.items()]


def run_floor(packets: list[bytes], plan: list[tuple[int, int, list[int]]]) -> tuple[int, int]:
    cc: Any = av.CodecContext.create("h264", "r")
    n = decoded = 0
    for k, last, sampled in plan:
        cc.flush_buffers()
        want = set(sampled)
        for i in range(k, last + 1):
            p = av.Packet(packets[i])
            p.pts = i
            decoded += 1
            for f in cc.decode(p):
                if int(f.pts) in want:
                    f.to_ndarray(format="rgb24")
                    n += 1
    return n, decoded


def timed(fn: Callable[[], tuple[int, int]], repeat: int) -> tuple[float, float, tuple[int, int]]:
    """Median wall and CPU seconds of ``repeat`` runs, and the last result."""
    walls, cpus = [], []
    out = (0, 0)
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


NAIVE_SCRIPT = """
import sys, av, cv2, numpy as np
from pathlib import Path
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from logscan.logs.grid import select_sample_indices
out = Path(sys.argv[2]); out.mkdir(parents=True, exist_ok=True)
with open(sys.argv[1], "rb") as fh:
    r = make_reader(fh, decoder_factories=[DecoderFactory()])
    msgs = [(m.log_time, bytes(d.data)) for _, _, m, d in r.iter_decoded_messages([sys.argv[3]])]
chosen = {int(i) for i in select_sample_indices(np.array([t for t, _ in msgs]), 2.0)}
cc = av.CodecContext.create("h264", "r")
for i, (t, data) in enumerate(msgs):
    p = av.Packet(data); p.pts = i
    for f in cc.decode(p):
        if int(f.pts) in chosen:
            bgr = f.to_ndarray(format="bgr24")
            (out / f"{msgs[int(f.pts)][0]}.jpg").write_bytes(cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
"""


def whole_process(path: Path, work: Path, repeat: int) -> tuple[float, float]:
    exe = Path(sys.executable)
    logscan_cmd = [str(exe.parent / "logscan"), "frames", str(path), "--rate", "2"]
    walls: dict[str, list[float]] = {"logscan": [], "naive": []}
    for k in range(repeat):
        for name, cmd in (
            ("logscan", [*logscan_cmd, "--out", str(work / f"frames-{k}")]),
            ("naive", [str(exe), "-c", NAIVE_SCRIPT, str(path), str(work / f"naive-{k}"), TOPIC]),
        ):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "CI": "1"})
            walls[name].append(time.perf_counter() - t0)
            shutil.rmtree(work / (f"frames-{k}" if name == "logscan" else f"naive-{k}"))
    return statistics.median(walls["logscan"]), statistics.median(walls["naive"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="logscan-bench-video-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"{args.seconds:g} s, {W}x{H}, {HZ} Hz H.264 (libx264), 2 Hz sampling; {os.cpu_count()} cores")  # fmt: skip
    try:
        for gop_s in (1, 2):
            times, packets, keys = encode(args.seconds, gop_s * HZ)
            path = write_mcap(work / f"gop{gop_s}s.mcap", times, packets)
            plan = floor_plan(times, keys)
            run_logscan(path)  # warm the page cache and the imports
            lw, lc, (ln, ldec) = timed(lambda p=path: run_logscan(p), args.repeat)
            nw, nc, (nn, ndec) = timed(lambda p=path: run_naive(p), args.repeat)
            fw, fc, (fn_, fdec) = timed(lambda k=packets, q=plan: run_floor(k, q), args.repeat)
            assert ln == nn == fn_, (ln, nn, fn_)
            size = path.stat().st_size / 1e6
            rate = 8 * sum(map(len, packets)) / args.seconds / 1e6
            print(f"\nGOP {gop_s} s ({gop_s * HZ} frames): {len(packets)} packets, {size:.1f} MB ({rate:.1f} Mbit/s), {ln} sampled frames")  # fmt: skip
            print(f"  logscan sample_frames  {lw:6.3f} s wall  {lc:6.3f} s CPU  {ldec:5d} packets decoded ({ldec / ln:.2f} per sampled frame)")  # fmt: skip
            print(f"  naive (decode all)     {nw:6.3f} s wall  {nc:6.3f} s CPU  {ndec:5d} packets decoded ({ndec / nn:.2f} per sampled frame)")  # fmt: skip
            print(f"  floor (from keyframes) {fw:6.3f} s wall  {fc:6.3f} s CPU  {fdec:5d} packets decoded ({fdec / fn_:.2f} per sampled frame)")  # fmt: skip
            print(f"  logscan / floor = {lw / fw:.2f}x wall, {lc / fc:.2f}x CPU (target <= 1.25x)")
            print(f"  naive / logscan = {nw / lw:.2f}x wall, {nc / lc:.2f}x CPU (target >= 1.7x at GOP 1 s)")  # fmt: skip
            pl, pn = whole_process(path, work, args.repeat)
            print(f"  whole process: logscan frames {pl:.2f} s, naive script {pn:.2f} s -> {pn / pl:.2f}x")  # fmt: skip
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
