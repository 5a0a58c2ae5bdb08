"""The frame index at fleet scale: a synthetic run of 1,000,000 frames (384-d text, 1280-d image).

Builds the index through ``logscan.search.store.FrameIndex`` exactly as the scan's sink does
(one ``replace_log`` per log of ``--per-log`` frames, then ``optimize``: compaction and the
IVF-SQ index on both vector columns), and prints

* the build time per 10k frames (rows written, and the vector indexes built);
* query latency p50 / p99 of the engine (the 10 nearest frames, filtered or not) and of
  the whole ``logscan.find`` call, for text queries (the text column) and like-queries
  (the image column, and both);
* recall@10 of the engine against exact search (numpy, float64, over every frame);
* the index's size on disk;

and the ratio of an exact scan of the same table (LanceDB without its vector index: the
baseline, measured here in the same run) to the engine's p50.

Vectors are clustered like a fleet's frames (a frame is one of ``--scenes`` scenes plus
noise: consecutive frames repeat a scene); they are generated per chunk from a seed, so
neither the build nor the exact search holds more than one chunk (``--per-log`` rows) at a
time: memory stays near 1 GB whatever ``--frames`` is. Stored as float32 (docs/search.md).

    .venv/bin/python bench/find.py                    # 1M frames, several minutes
    .venv/bin/python bench/find.py --frames 100000    # a quick look
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


class Synthetic:
    """Frames of ``scenes`` scenes: per log, runs of frames of one scene, plus noise."""

    def __init__(self, frames: int, per_log: int, scenes: int, noise: float) -> None:
        self.frames, self.per_log, self.scenes, self.noise = frames, per_log, scenes, noise
        rng = np.random.default_rng(1)
        self.text_c = rng.standard_normal((scenes, 384)).astype(np.float32)
        self.image_c = rng.standard_normal((scenes, 1280)).astype(np.float32)

    @property
    def logs(self) -> int:
        return (self.frames + self.per_log - 1) // self.per_log

    def chunk(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng(1000 + k)
        n = min(self.per_log, self.frames - k * self.per_log)
        scene = np.repeat(rng.integers(0, self.scenes, n // 20 + 1), 20)[:n]  # 10 s per scene
        text = _unit(
            self.text_c[scene] + self.noise * rng.standard_normal((n, 384)).astype(np.float32)
        )
        image = _unit(
            self.image_c[scene] + self.noise * rng.standard_normal((n, 1280)).astype(np.float32)
        )
        return scene, text, image

    def table(self, k: int) -> object:
        import pyarrow as pa

        from logscan.search.rows import vector_array
        from logscan.search.schema import COLUMNS, schema

        scene, text, image = self.chunk(k)
        n = len(scene)
        t_ns = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 500_000_000
        values = {
            "log": [f"fleet/log_{k:05d}.mcap"] * n, "topic": ["/camera/front/image"] * n,
            "t_ns": t_ns, "t_s": np.arange(n) * 0.5, "digest": [f"{k}-{i}" for i in range(n)],
            "profile": ["driving" if k % 2 else "manipulation"] * n,
            "description": [f"- scene {s}" for s in scene], "observed": [True] * n,
            "flagged": (np.arange(n) % 10 == 0), "judged": [True] * n, "detectors": [""] * n,
            "interval": [-1] * n, "interval_key": [""] * n, "thumb": [""] * n, "has_image": [True] * n,
        }  # fmt: skip
        sch = schema()
        arrays = [pa.array(values[c], type=sch.field(c).type) for c, _ in COLUMNS]
        arrays += [vector_array(text, 384), vector_array(image, 1280)]
        return pa.Table.from_arrays(arrays, schema=sch)

    def exact(self, queries: np.ndarray, column: str, k: int = 10) -> tuple[list[set[str]], float]:
        """The exact top-k digests of each query (one pass over every chunk), and the seconds
        one query takes that way (numpy, float64 scores)."""
        best = np.full((len(queries), k), -np.inf)
        ids = np.full((len(queries), k), "", dtype=object)
        spent = 0.0
        for c in range(self.logs):
            _, text, image = self.chunk(c)
            bank = text if column == "text_vec" else image
            t0 = time.perf_counter()
            s = queries.astype(np.float64) @ bank.astype(np.float64).T
            spent += time.perf_counter() - t0
            names = np.array([f"{c}-{i}" for i in range(bank.shape[0])], dtype=object)
            allv = np.concatenate([best, s], axis=1)
            alli = np.concatenate([ids, np.broadcast_to(names, s.shape)], axis=1)
            top = np.argsort(-allv, axis=1)[:, :k]
            best, ids = np.take_along_axis(allv, top, 1), np.take_along_axis(alli, top, 1)
        return [set(r) for r in ids], spent / len(queries)


def _pct(xs: list[float]) -> str:
    xs = sorted(xs)
    p99 = xs[min(len(xs) - 1, round(0.99 * (len(xs) - 1)))]
    return f"p50 {statistics.median(xs) * 1e3:7.1f} ms   p99 {p99 * 1e3:7.1f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--per-log", type=int, default=10_000)
    ap.add_argument("--scenes", type=int, default=5_000)
    ap.add_argument(
        "--noise", type=float, default=0.06, help="per-dimension noise on a scene's vector"
    )
    ap.add_argument("--queries", type=int, default=100)
    ap.add_argument(
        "--dir", type=Path, default=None, help="where the run is built (default: a temp dir)"
    )
    ap.add_argument(
        "--queries-only", action="store_true", help="only query the run --dir holds, built before"
    )
    args = ap.parse_args()

    from logscan.search.store import FrameIndex

    data = Synthetic(args.frames, args.per_log, args.scenes, args.noise)
    run = (args.dir or Path(tempfile.mkdtemp(prefix="bench-find-"))) / "run"
    if not args.queries_only:
        shutil.rmtree(run, ignore_errors=True)
    run.mkdir(parents=True, exist_ok=True)
    (run / "run.json").write_text('{"root": "/fleet"}')
    print(
        f"{args.frames:,} frames in {data.logs} logs of {args.per_log:,}; {args.scenes:,} scenes; {run}",
        flush=True,
    )

    if args.queries_only:
        _queries(args, data, run)
        return
    idx = FrameIndex.create_or_open(run)
    t0 = time.perf_counter()
    gen = 0.0
    for k in range(data.logs):
        g = time.perf_counter()
        rows = data.table(k)
        gen += time.perf_counter() - g
        idx.replace_log(f"fleet/log_{k:05d}.mcap", rows)
    write_s = time.perf_counter() - t0 - gen
    t1 = time.perf_counter()
    idx.optimize()
    ann_s = time.perf_counter() - t1
    from logscan.search.schema import INDEX_FORMAT, write_manifest

    write_manifest(run, {"format": INDEX_FORMAT, "logs": {}})
    per10k = 10_000 / args.frames
    print(f"build: rows written {write_s:.1f} s ({write_s * per10k:.2f} s per 10k frames), "
          f"vector indexes {ann_s:.1f} s ({ann_s * per10k:.2f} s per 10k); "
          f"total {(write_s + ann_s) * per10k:.2f} s per 10k frames", flush=True)  # fmt: skip
    size = subprocess.run(
        ["du", "-sb", str(run / "index")], capture_output=True, text=True
    ).stdout.split()[0]
    print(
        f"size on disk: {int(size) / 2**30:.2f} GiB ({int(size) / args.frames:,.0f} bytes per frame)",
        flush=True,
    )

    _queries(args, data, run)


def _queries(args: argparse.Namespace, data: Synthetic, run: Path) -> None:
    from logscan.search.store import FrameIndex

    rng = np.random.default_rng(7)
    scenes = rng.integers(0, args.scenes, args.queries)
    text_q = _unit(
        data.text_c[scenes] + 0.05 * rng.standard_normal((args.queries, 384)).astype(np.float32)
    )
    _, _, img = data.chunk(int(rng.integers(0, data.logs)))
    image_q = img[rng.integers(0, len(img), args.queries)]
    idx = FrameIndex.open(run)
    for name, column, queries in (
        ("text", "text_vec", text_q),
        ("like (image)", "image_vec", image_q),
    ):
        truth, exact_s = data.exact(queries, column)
        lat, lat_f, recall = [], [], []
        for q, want in zip(queries, truth, strict=True):
            t = time.perf_counter()
            got = idx.nearest(column, q, where=None, limit=10, columns=["digest"])
            lat.append(time.perf_counter() - t)
            recall.append(len(want & set(got["digest"].to_pylist())) / 10)
            t = time.perf_counter()
            idx.nearest(
                column,
                q,
                where="profile = 'driving' AND flagged = true",
                limit=10,
                columns=["digest"],
            )
            lat_f.append(time.perf_counter() - t)
        flat = []
        for q in queries[:5]:  # the baseline: the same engine without its vector index
            t = time.perf_counter()
            idx.table.search(q, vector_column_name=column).distance_type(
                "dot"
            ).bypass_vector_index().limit(10).select(["digest", "_distance"]).to_arrow()
            flat.append(time.perf_counter() - t)
        ratio = statistics.median(flat) / statistics.median(lat)
        print(f"{name:13s} engine, top 10:     {_pct(lat)}   recall@10 {np.mean(recall):.3f}   "
              f"exact scan of the same table: p50 {statistics.median(flat) * 1e3:.0f} ms "
              f"(ratio {ratio:.0f}x); numpy over the vectors in memory: {exact_s * 1e3:.1f} ms a query", flush=True)  # fmt: skip
        print(
            f"{name:13s} engine, filtered:   {_pct(lat_f)}   (profile = 'driving' AND flagged)",
            flush=True,
        )

    import logscan

    def timed(call: object, n: int) -> list[float]:
        out = []
        for i in range(n):
            t = time.perf_counter()
            call(i)  # type: ignore[operator]
            out.append(time.perf_counter() - t)
        return out

    logscan.find(run, "warm up", top=10)  # loads MiniLM once
    n = min(40, args.queries)
    text = timed(lambda i: logscan.find(run, f"scene {i}: a car on the road", top=10), n)
    print(
        f"find (text):           {_pct(text)}   the whole call: encode, candidates, merge",
        flush=True,
    )
    like = timed(
        lambda i: logscan.find(
            run, like=f"fleet/log_{i % data.logs:05d}.mcap@{i}", by="both", top=10
        ),
        n,
    )
    print(f"find (like, both):     {_pct(like)}", flush=True)
    if args.dir is None:
        shutil.rmtree(run.parent, ignore_errors=True)


if __name__ == "__main__":
    main()
