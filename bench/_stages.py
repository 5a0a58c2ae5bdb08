"""Stage profile of one in-process cold scan: exclusive seconds per stage (for bench/scan.py).

The scan's own functions are wrapped (nothing in logscan is changed): a stack of
timers gives each stage its *exclusive* time, so the backbone inside a detector
call, or the image decode inside the frame sampler, is not counted twice.
"""

from __future__ import annotations

import functools
import inspect
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any


class StageTimer:
    """Exclusive wall seconds per stage name, and calls per stage."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[Any]] = []  # [stage, start, child seconds]

    def _enter(self, stage: str) -> None:
        self._stack.append([stage, time.perf_counter(), 0.0])

    def _exit(self) -> None:
        stage, start, child = self._stack.pop()
        total = time.perf_counter() - start
        self.seconds[stage] += total - child
        self.calls[stage] += 1
        if self._stack:
            self._stack[-1][2] += total

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        if inspect.isgeneratorfunction(fn):

            @functools.wraps(fn)
            def gen(*a: Any, **kw: Any) -> Iterator[Any]:
                it = fn(*a, **kw)
                while True:
                    self._enter(stage)
                    try:
                        item = next(it)
                    except StopIteration:
                        return
                    finally:
                        self._exit()
                    yield item

            return gen

        @functools.wraps(fn)
        def call(*a: Any, **kw: Any) -> Any:
            self._enter(stage)
            try:
                return fn(*a, **kw)
            finally:
                self._exit()

        return call

    def patch(self, owner: Any, attr: str, stage: str) -> None:
        setattr(owner, attr, self.wrap(stage, getattr(owner, attr)))


def instrument(timer: StageTimer) -> None:
    """Wrap the stages of the scan in this process."""
    import logscan.describe as describe
    import logscan.logs as logs
    import logscan.logs.discover as discover
    import logscan.logs.sampling as sampling
    import logscan.models as models
    import logscan.outputs.sinks as sinks
    from logscan.detectors import features
    from logscan.logs.bag_mcap import McapBag
    from logscan.logs.bag_reader import RosbagLog
    from logscan.logs.mcap_reader import McapLog
    from logscan.pipeline import stages

    timer.patch(logs, "open_log", "open/read (open, index, info)")
    timer.patch(discover, "open_log", "open/read (open, index, info)")
    timer.patch(logs, "sample_frames", "open/read (frames)")
    for cls in (McapLog, RosbagLog, McapBag):
        timer.patch(cls, "decode", "decode (message deserialisation)")
    timer.patch(sampling, "decode_image", "decode (JPEG/raw to RGB)")
    timer.patch(describe, "context_for", "describe (perception context)")
    timer.patch(stages.DescribeStage, "compute", "describe (frames)")
    timer.patch(features.FeatureExtractor, "preprocess", "backbone (preprocess)")
    timer.patch(features.FeatureExtractor, "extract", "backbone (EfficientNet-Lite0)")
    timer.patch(stages.DetectStage, "compute", "detectors (heads, text embedding)")
    timer.patch(stages.JudgeStage, "compute", "llm")
    timer.patch(models, "collect_nominal", "fit (collect nominal)")
    timer.patch(models, "fit_profile", "fit (train detectors)")
    for cls in (sinks.ThumbnailSink, sinks.RecordingSink, sinks.TablesSink, sinks.ReportSink):
        for hook in ("on_frame", "on_log_done", "on_run_done"):
            if hook in vars(cls):
                timer.patch(cls, hook, f"sinks ({cls.__name__})")


def profile_scan(root: Path, out: Path, cache: Path, overrides: dict[str, Any]) -> None:
    """One instrumented cold scan of ``root``; prints the stage table and frames/s."""
    timer = StageTimer()
    t0 = time.perf_counter()
    from logscan.pipeline import scan

    imports = time.perf_counter() - t0
    instrument(timer)
    t1 = time.perf_counter()
    run = scan(root, {**overrides, "scan.cache": str(cache)}, out=out)
    wall = time.perf_counter() - t1
    frames = int(run.summary.get("frames", 0))
    print(f"# stage profile: in-process cold scan of {root} ({frames} frames)")
    print(f"  {'import logscan.pipeline':42s} {imports:7.1f} s")
    for stage, s in sorted(timer.seconds.items(), key=lambda kv: -kv[1]):
        print(f"  {stage:42s} {s:7.1f} s  {100 * s / wall:5.1f} %  ({timer.calls[stage]} calls)")
    rest = wall - sum(timer.seconds.values())
    print(f"  {'other (fusion, intervals, glue)':42s} {rest:7.1f} s  {100 * rest / wall:5.1f} %")
    print(f"  {'total':42s} {wall:7.1f} s  -> {frames / wall:.2f} frames/s end to end")
    scan_s = wall - timer.seconds.get("fit (collect nominal)", 0.0)
    scan_s -= timer.seconds.get("fit (train detectors)", 0.0)
    print(
        f"  {'without fitting the detectors':42s} {scan_s:7.1f} s  -> {frames / scan_s:.2f} frames/s"
    )
