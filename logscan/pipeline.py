"""``logscan scan``: discover -> sample -> describe -> detect -> fuse -> intervals -> outputs.

The pipeline owns everything the stages must not: the cache, batching,
concurrency, progress and resume. Each log is scanned on its own (a broken log
is reported in one line and the batch goes on); frames are streamed in batches
so memory does not grow with log length; every stage result is cached by the
content it came from, so a second scan of an unchanged tree recomputes nothing
and a killed scan resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import islice
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from logscan import __version__
from logscan._io import atomic_write_text
from logscan.cache import Cache, make_key
from logscan.config import ScanConfig, load_config
from logscan.coverage import (
    CoverageError,
    corrupt_warning,
    count_coverage,
    coverage_warnings,
    images_only_note,
)
from logscan.errors import ConfigError, LogscanError
from logscan.models import ModelStore, prepare_image, profile_of
from logscan.records import (
    Frame,
    FrameResult,
    Interval,
    LogInfo,
    PerceptionLink,
    SceneDescription,
    Verdict,
)
from logscan.scan_codec import description_from_json, description_to_json

log = logging.getLogger("logscan")
T = TypeVar("T")

#: One sampled frame between the stages: (topic, t_ns, digest, description, scores).
FrameRow = tuple[str, int, str, SceneDescription, dict[str, float]]

#: Namespaces of the shared cache.
NS_DESCRIBE = "describe"
NS_DETECT = "detect"


def _libc_trim() -> Callable[[], Any] | None:
    """glibc's ``malloc_trim``, where there is one.

    torch's CPU kernels allocate and free large, differently sized buffers per
    batch; glibc keeps the freed memory in its arenas, so without a trim a scan's
    RSS grew with log length (564 -> 1954 MiB for a log 10x as long) although
    nothing was retained. Trimming after each batch keeps it flat.
    """
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    return lambda: trim(0)


_TRIM = _libc_trim()


def _batched(items: Iterable[T], n: int) -> Iterator[list[T]]:
    it = iter(items)
    while batch := list(islice(it, n)):
        yield batch


def log_id(path: Path, root: Path) -> str:
    """A log's name in results: its path relative to the scanned root (POSIX)."""
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        return path.name
    return rel.as_posix() if str(rel) != "." else path.name


def slug(text: str) -> str:
    keep = [c if c.isalnum() or c in "-_." else "_" for c in text.strip("/")]
    return "".join(keep) or "log"


# --------------------------------------------------------------------------- progress
class Progress:
    """What the pipeline reports while it runs; the CLI renders it with rich."""

    def log_started(self, name: str, frames_expected: int) -> None: ...
    def stage(self, name: str, total: int | None = None) -> None: ...
    def frames_done(self, n: int) -> None: ...
    def log_finished(self, name: str, error: str | None) -> None: ...


@dataclass
class ScanSummary:
    logs: int = 0
    logs_failed: int = 0
    frames: int = 0
    frames_flagged: int = 0
    intervals: int = 0
    detector_computations: int = 0
    detector_cache_hits: int = 0
    describe_computations: int = 0
    llm_requests: int = 0
    llm_retried: int = 0
    llm_failed: int = 0
    llm_skipped_by_breaker: int = 0
    llm_cache_hits: int = 0
    llm_skipped_by_cascade: int = 0
    #: Frames the LLM was not asked about because no perception described them.
    llm_skipped_unobserved: int = 0
    llm_undetermined: int = 0
    #: "<endpoint>: <cause>" once the LLM endpoint's circuit breaker opened.
    llm_breaker: str = ""
    corrupt_frames: int = 0
    #: Description states of the sampled frames (``described`` + ``empty`` = observed).
    frames_described: int = 0
    frames_empty: int = 0
    frames_unmatched: int = 0
    frames_no_source: int = 0
    #: Frames no fused detector observed (``flag_fused`` is null): never counted as normal.
    frames_unobserved: int = 0
    #: Logs with a camera that has no perception (judged from images only).
    logs_images_only: int = 0
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    #: One-line notes that are not problems (e.g. "judged from images only").
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class Run:
    """A finished scan: the same tables the CLI writes, as pandas DataFrames."""

    dir: Path
    frames: pd.DataFrame
    intervals: pd.DataFrame
    meta: dict[str, Any]

    @property
    def summary(self) -> dict[str, Any]:
        return dict(self.meta.get("summary", {}))

    @classmethod
    def load(cls, run_dir: Path | str) -> Run:
        run_dir = Path(run_dir)
        meta_path = run_dir / "run.json"
        if not meta_path.is_file():
            raise LogscanError(f"{str(run_dir)!r}: not a logscan run directory (no run.json)")
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        frames = pd.read_parquet(run_dir / "results.parquet")
        intervals = pd.read_parquet(run_dir / "intervals.parquet")
        return cls(run_dir, frames, intervals, meta)


# --------------------------------------------------------------------------- scanner
class Scanner:
    """Runs one scan of a directory (or a single log) into a run directory."""

    def __init__(
        self,
        cfg: ScanConfig,
        root: Path,
        out: Path,
        *,
        progress: Progress | None = None,
        cache: Cache | None = None,
    ) -> None:
        self.cfg = cfg
        self.root = Path(root)
        self.out = Path(out)
        self.progress = progress or Progress()
        self.cache = cache if cache is not None else Cache(Path(cfg.cache))
        self.summary = ScanSummary()
        self.models = ModelStore(cfg, self.cache)
        self._describer: Any = None
        self._monitors: dict[str, Any] = {}
        self._backend: Any = None
        self._llm_models: set[str] = set()
        #: Per log, what ``scan_log`` learned besides its results (coverage, corrupt frames).
        self._log_extra: dict[str, dict[str, Any]] = {}

    # -- stage objects, built lazily (a scan of zero logs loads no model) ---------------
    def describer(self) -> Any:
        if self._describer is None:
            from logscan.describe import describer_from_config

            self._describer = describer_from_config(self.cfg.describe)
        return self._describer

    def monitor(self, profile: str) -> Any | None:
        if self.cfg.llm.backend == "none":
            return None
        if profile not in self._monitors:
            from logscan.llm import Monitor, make_backend

            llm = self.cfg.llm
            if self._backend is None:
                opts: dict[str, Any] = {}
                if llm.backend == "openai":
                    from logscan.llm import OpenAIBackend

                    self._backend = OpenAIBackend.from_config(llm)
                else:
                    if llm.model_path:
                        opts = {"model_path": llm.model_path}
                    self._backend = make_backend(llm.backend, **opts)
            self._monitors[profile] = Monitor(
                self._backend,
                profile=profile,
                cache=self.cache,
                ensemble=llm.ensemble,
                temperature=llm.temperature,
                concurrency=llm.concurrency,
                capabilities_ttl_s=llm.capabilities_ttl_s,
            )
        return self._monitors[profile]

    # -- the scan -------------------------------------------------------------------------
    def run(self) -> Run:
        from logscan.logs import find_logs

        start = time.perf_counter()
        nominal_dir = self.models.nominal_dir(self.root)
        paths = [p for p in find_logs(self.root) if not _inside(p, nominal_dir)]
        self.summary.logs = len(paths)
        self.out.mkdir(parents=True, exist_ok=True)
        all_results: list[FrameResult] = []
        all_intervals: list[Interval] = []
        thumbs: dict[tuple[str, str, int], str] = {}
        rrds: dict[str, str] = {}
        logs_meta: dict[str, dict[str, Any]] = {}
        for done, path in enumerate(paths):
            if self._llm_stopped(done, len(paths)):
                break
            name = log_id(path, self.root)
            try:
                results, intervals, info, profile = self.scan_log(
                    path, name, first_interval_id=len(all_intervals), thumbs=thumbs, rrds=rrds
                )
            except LogscanError as err:
                self.summary.logs_failed += 1
                self.summary.errors.append(f"{name}: {err}")
                self.progress.log_finished(name, str(err))
                continue
            except Exception as err:  # one bad log never stops the batch
                self.summary.logs_failed += 1
                self.summary.errors.append(f"{name}: unexpected {type(err).__name__}: {err}")
                log.exception("unexpected error scanning %s", name)
                self.progress.log_finished(name, str(err))
                continue
            all_results.extend(results)
            all_intervals.extend(intervals)
            logs_meta[name] = {
                "format": info.format,
                "duration_s": info.duration_s,
                "profile": profile,
                "frames": len(results),
                "flagged": sum(r.fused_flag is True for r in results),
                "unobserved": sum(r.fused_flag is None for r in results),
                "intervals": len(intervals),
                **self._log_extra.pop(name, {}),
            }
            self.progress.log_finished(name, None)
        self.summary.notes.extend(self.models.notes)
        self.summary.frames = len(all_results)
        self.summary.frames_flagged = sum(r.fused_flag is True for r in all_results)
        self.summary.frames_unobserved = sum(r.fused_flag is None for r in all_results)
        for r in all_results:
            state = r.description.state if r.description is not None else "no_source"
            key = f"frames_{state}"
            setattr(self.summary, key, getattr(self.summary, key, 0) + 1)
        self.summary.intervals = len(all_intervals)
        self._llm_stopped(len(paths), len(paths))
        for mon in self._monitors.values():
            st = mon.stats
            self.summary.llm_requests += st.requests
            self.summary.llm_retried += st.retried
            self.summary.llm_failed += st.failed
            self.summary.llm_skipped_by_breaker += st.skipped_by_breaker
            self.summary.llm_cache_hits += st.cache_hits
            self.summary.llm_undetermined += st.undetermined
            for w in mon.warnings:
                if w not in self.summary.warnings:
                    self.summary.warnings.append(w)
        self.summary.wall_s = round(time.perf_counter() - start, 3)
        self.progress.stage("outputs")
        return self.write_outputs(all_results, all_intervals, thumbs, rrds, logs_meta)

    def _llm_stopped(self, done: int, total: int) -> bool:
        """Whether the LLM endpoint's breaker opened and the scan must stop (no ``keep_going``)."""
        tripped = next((m.tripped for m in self._monitors.values() if m.tripped), None)
        if tripped is None:
            return False
        if not self.summary.llm_breaker:
            self.summary.llm_breaker = tripped
            if self.cfg.llm.keep_going:
                self.summary.warnings.append(
                    f"LLM not run on the remaining frames: {tripped} (finished with the other detectors)"
                )
            else:
                self.summary.errors.append(
                    f"LLM endpoint unusable, scan stopped after {done} of {total} logs: {tripped}"
                )
        return not self.cfg.llm.keep_going

    def scan_log(
        self,
        path: Path,
        name: str,
        *,
        first_interval_id: int,
        thumbs: dict[tuple[str, str, int], str],
        rrds: dict[str, str],
    ) -> tuple[list[FrameResult], list[Interval], LogInfo, str]:
        from logscan.describe import context_for
        from logscan.describe.coverage import vision_infos
        from logscan.intervals import build_intervals
        from logscan.logs import open_log, sample_frames
        from logscan.logs.sampling import SampleStats

        cfg = self.cfg
        with open_log(path) as lg:
            info: LogInfo = lg.info
            for w in info.warnings:
                self.summary.warnings.append(f"{name}: {w}")
            profile = profile_of(info) if cfg.profile == "auto" else cfg.profile
            cameras = [
                t
                for t in info.topics_with_role("camera")
                if not cfg.cameras or t.name in cfg.cameras
            ]
            if not cameras:
                raise LogscanError(f"{str(path)!r}: no camera topic to scan")
            expected = sum(
                max(1, int((t.end_ns - t.start_ns) / 1e9 * cfg.rate_hz) + 1)
                for t in cameras
                if t.start_ns is not None and t.end_ns is not None
            )
            self.progress.log_started(name, expected)
            # context topics, every camera's log times (the lag is measured against them)
            # and frame ids (for frame_id association)
            context = context_for(lg, self.describer(), info)
            links = self.links(name, context)
            self.progress.stage("detectors")
            bundle = self.models.bundle(profile)
            det_names = [
                d
                for d in cfg.detectors_for(profile)
                if bundle is not None and d in bundle.detectors
            ]
            writer = self._open_writer(name, rrds)
            rows: list[FrameRow] = []
            corrupt: dict[str, int] = {}
            self.progress.stage("frames", expected)
            try:
                for cam in cameras:
                    stats = SampleStats()
                    stream = sample_frames(
                        lg, cam.name, rate_hz=cfg.rate_hz, time_source=cfg.time_source, stats=stats
                    )
                    for batch in _batched(stream, cfg.batch_size):
                        descs = self.describe(batch, context)
                        scores = self.detect(bundle, det_names, batch, descs)
                        for i, (frame, desc) in enumerate(zip(batch, descs, strict=True)):
                            fs = {d: float(scores[d][i]) for d in scores}
                            rows.append((frame.topic, frame.t_ns, frame.digest, desc, fs))
                            if cfg.thumbnails:
                                from logscan.outputs.thumbs import write_thumbnail

                                thumbs[(name, frame.topic, frame.t_ns)] = write_thumbnail(
                                    self.out, replace(frame, log=name)
                                )
                            if writer is not None:
                                writer.add_frame(replace(frame, log=name), desc, None)
                        self.progress.frames_done(len(batch))
                        del batch, descs, scores
                        if _TRIM is not None:
                            _TRIM()
                    corrupt[cam.name] = len(stats.corrupt)
                    self.summary.corrupt_frames += len(stats.corrupt)
                    line = corrupt_warning(name, cam.name, stats.corrupt)
                    if line:
                        self.summary.warnings.append(line)
                self.check_coverage(name, [c.name for c in cameras], rows, links, corrupt, bundle)
                infos = vision_infos(context)
                if infos:  # the perception pipeline that produced the descriptions, where logged
                    self._log_extra[name]["vision_info"] = infos
                    self.summary.notes.extend(f"{name}: perception pipeline {i}" for i in infos)
                verdicts = self.judge(profile, bundle, rows)
                results = self.fuse(name, profile, bundle, det_names, rows, verdicts)
                results, intervals = build_intervals(
                    results,
                    max_gap_frames=cfg.intervals.max_gap_frames,
                    min_frames=cfg.intervals.min_frames,
                    first_id=first_interval_id,
                )
                if writer is not None:
                    writer.finish(results, intervals)
                    writer = None
            finally:
                if writer is not None:
                    writer.__exit__(None, None, None)
        return results, intervals, info, profile

    # -- coverage ---------------------------------------------------------------------------
    def links(self, name: str, context: Any) -> dict[str, PerceptionLink]:
        """How the describer ties each camera to its perception (describers that say so)."""
        describer = self.describer()
        if not hasattr(describer, "links"):
            return {}
        out: dict[str, PerceptionLink] = {}
        for link in describer.links(context):
            out[link.camera] = link
            for w in link.warnings:
                self.summary.warnings.append(w if name in w else f"{name}: {w}")
        return out

    def check_coverage(
        self,
        name: str,
        cameras: Sequence[str],
        rows: Sequence[FrameRow],
        links: Mapping[str, PerceptionLink],
        corrupt: Mapping[str, int],
        bundle: Any,
    ) -> None:
        """Count description states per camera; warn (or, ``strict``, fail) below min coverage."""
        cov = count_coverage(cameras, ((r[0], r[3]) for r in rows), links, corrupt)
        self._log_extra[name] = {
            "corrupt_frames": sum(corrupt.values()),
            "cameras": {c: v.to_json() for c, v in cov.items()},
        }
        lines = coverage_warnings(name, cov, self.cfg.min_coverage)
        if lines and self.cfg.strict:
            raise CoverageError(
                f"strict coverage check failed: {lines[0].removeprefix(name + ': ')}"
            )
        self.summary.warnings.extend(lines)
        image_dets = [
            d
            for d, det in (bundle.detectors.items() if bundle is not None else ())
            if det.kind == "image"
        ]
        note = images_only_note(name, cov, image_dets)
        if note:
            self.summary.logs_images_only += 1
            self.summary.notes.append(note)
            self._log_extra[name]["judged_from"] = "images"

    # -- stages -----------------------------------------------------------------------------
    def describe(self, frames: Sequence[Frame], context: Any) -> list[SceneDescription]:
        describer = self.describer()
        if not getattr(describer, "expensive", False):
            self.summary.describe_computations += len(frames)
            return list(describer.describe(frames, context))
        fp = getattr(describer, "fingerprint", describer.name)
        keys = [make_key(NS_DESCRIBE, fp, f.digest) for f in frames]
        out: list[SceneDescription | None] = []
        missing: list[int] = []
        for i, key in enumerate(keys):
            hit = self.cache.get_json(NS_DESCRIBE, key)
            out.append(description_from_json(hit) if hit is not None else None)
            if hit is None:
                missing.append(i)
        if missing:
            fresh = describer.describe([frames[i] for i in missing], context)
            self.summary.describe_computations += len(missing)
            for i, desc in zip(missing, fresh, strict=True):
                out[i] = desc
                self.cache.put_json(NS_DESCRIBE, keys[i], description_to_json(desc))
        return [d for d in out if d is not None]

    def detect(
        self,
        bundle: Any,
        names: Sequence[str],
        frames: Sequence[Frame],
        descs: Sequence[SceneDescription],
    ) -> dict[str, np.ndarray]:
        """Score a batch with every detector, through the cache.

        Text detectors score only observed descriptions: an unobserved frame
        (``unmatched`` / ``no_source``) gets NaN from them, never the score of an empty text.
        """
        out: dict[str, np.ndarray] = {}
        if bundle is None or not names:
            return out
        image_names = [n for n in names if bundle.detectors[n].kind == "image"]
        text_names = [n for n in names if bundle.detectors[n].kind == "text"]
        observed = [i for i, d in enumerate(descs) if d.observed]
        for kind, dnames in (("image", image_names), ("text", text_names)):
            if not dnames:
                continue
            rows = list(range(len(frames))) if kind == "image" else observed
            content = [frames[i].digest if kind == "image" else descs[i].digest() for i in rows]
            keys = {
                n: [make_key(NS_DETECT, bundle.fingerprint, n, c) for c in content] for n in dnames
            }
            values = {n: np.full(len(frames), np.nan) for n in dnames}
            missing: set[int] = set()
            for n in dnames:
                for j, key in enumerate(keys[n]):
                    hit = self.cache.get_json(NS_DETECT, key)
                    if hit is None:
                        missing.add(j)
                    else:
                        values[n][rows[j]] = float(hit)
            todo = sorted(missing)
            self.summary.detector_cache_hits += (len(content) - len(todo)) * len(dnames)
            if todo:
                self.summary.detector_computations += len(todo) * len(dnames)
                if kind == "image":
                    images = [prepare_image(frames[rows[j]].image) for j in todo]
                    fresh = bundle.score_images(images, names=dnames)
                else:
                    batch = [descs[rows[j]] for j in todo]
                    fresh = {n: bundle.score(n, batch) for n in dnames}
                for n in dnames:
                    arr = np.asarray(fresh[n], dtype=np.float64)
                    values[n][[rows[j] for j in todo]] = arr
                    self.cache.put_many(
                        NS_DETECT,
                        [
                            (keys[n][j], json.dumps(float(v)).encode())
                            for j, v in zip(todo, arr, strict=True)
                        ],
                    )
            out.update(values)
        return out

    def judge(
        self,
        profile: str,
        bundle: Any,
        rows: Sequence[FrameRow],
    ) -> list[Verdict | None]:
        """Ask the LLM about the observed frames (behind the cascade, where it is on).

        An unobserved frame is never sent: the LLM would judge an empty text as a
        normal scene. It keeps no verdict and counts in ``llm_skipped_unobserved``.
        """
        monitor = self.monitor(profile)
        if monitor is None or not rows:
            return [None] * len(rows)
        ask = [i for i, row in enumerate(rows) if row[3].observed]
        self.summary.llm_skipped_unobserved += len(rows) - len(ask)
        if self.cfg.cascade and bundle is not None:
            worth = [i for i in ask if self._worth_asking(bundle, rows[i][4])]
            self.summary.llm_skipped_by_cascade += len(ask) - len(worth)
            ask = worth
        verdicts: list[Verdict | None] = [None] * len(rows)
        self.progress.stage("llm", len(ask))
        answered: list[Verdict] = []
        for chunk in _batched(iter(ask), max(64, 8 * self.cfg.llm.concurrency)):
            answered.extend(monitor.judge([rows[i][3] for i in chunk]))
            self.progress.frames_done(len(chunk))
        for i, v in zip(ask, answered, strict=True):
            verdicts[i] = v
            if v.model:
                self._llm_models.add(f"{v.backend}:{v.model}")
        return verdicts

    def _worth_asking(self, bundle: Any, scores: Mapping[str, float]) -> bool:
        margin = self.cfg.llm.cascade_margin
        for name, score in scores.items():
            det = bundle.detectors[name]
            thr = bundle.offsets()[name]
            if np.isnan(score):
                return True
            if score > thr:
                return True
            if det.kind == "text" and score > margin * thr:
                return True
        return False

    def fuse(
        self,
        name: str,
        profile: str,
        bundle: Any,
        det_names: Sequence[str],
        rows: Sequence[FrameRow],
        verdicts: Sequence[Verdict | None],
    ) -> list[FrameResult]:
        """One fused flag per frame over the fused detectors that observed it.

        The observers of a frame are the fused detectors that scored it (a finite
        score; for ``llm`` a verdict of ``normal`` or ``anomaly``, never
        ``undetermined``). For a ``no_source`` frame (a camera without perception)
        the profile's image detectors join the fused set, so a camera-only log is
        judged from its pixels. ``fused_flag`` is the fusion rule over the
        observers, and ``None`` (unobserved) where no fused detector observed the
        frame: an unmatched frame is never a fused ``False``.
        """
        from logscan.intervals import fuse_frames

        base = [d for d in self.cfg.fused_for(profile) if d in det_names or d == "llm"]
        dets = {d: bundle.detectors[d] for d in det_names}
        fusion = self.cfg.fusion
        per_frame, fused = fuse_frames(
            [row[4] for row in rows],
            [row[3].state == "no_source" for row in rows],
            verdicts,
            {d: bundle.offsets()[d] for d in dets},
            fused=base,
            image_detectors=[d for d, det in dets.items() if det.kind == "image"],
            known={*det_names, *self.cfg.fused_for(profile), "llm"},
            mode=fusion.mode,
            k=fusion.k,
            weights=dict(fusion.weights) or None,
            weighted_threshold=fusion.weighted_threshold,
        )
        return [
            FrameResult(
                log=name,
                topic=row[0],
                t_ns=row[1],
                digest=row[2],
                description=row[3],
                scores=tuple(per_frame[i]),
                verdict=verdicts[i],
                fused_flag=fused[i],
            )
            for i, row in enumerate(rows)
        ]

    # -- outputs ----------------------------------------------------------------------------
    def _open_writer(self, name: str, rrds: dict[str, str]) -> Any | None:
        if not self.cfg.recordings:
            return None
        from logscan.outputs.rerun import RecordingWriter

        rel = f"recordings/{slug(name)}.rrd"
        rrds[name] = rel
        writer = RecordingWriter(
            self.out / rel, log_name=name, recording_id=str(uuid.uuid4()), application_id="logscan"
        )
        writer.__enter__()
        return writer

    def write_outputs(
        self,
        results: list[FrameResult],
        intervals: list[Interval],
        thumbs: Mapping[tuple[str, str, int], str],
        rrds: Mapping[str, str],
        logs_meta: Mapping[str, Any],
    ) -> Run:
        from logscan.outputs.tables import intervals_frame, results_frame, write_parquet

        frames_df = results_frame(results)
        if len(frames_df):
            frames_df["thumb"] = [thumbs.get((r.log, r.topic, r.t_ns), "") for r in results]
        intervals_df = intervals_frame(intervals)
        write_parquet(frames_df, self.out / "results.parquet")
        write_parquet(intervals_df, self.out / "intervals.parquet")
        meta = self.meta(rrds, logs_meta)
        atomic_write_text(self.out / "run.json", json.dumps(meta, indent=2, default=str))
        if self.cfg.report:
            from logscan.outputs.html import write_report

            write_report(self.out, frames_df, intervals_df, meta)
        return Run(self.out, frames_df, intervals_df, meta)

    def meta(self, rrds: Mapping[str, str], logs_meta: Mapping[str, Any]) -> dict[str, Any]:
        cfg = self.cfg
        detectors: dict[str, Any] = {}
        for profile, bundle in self.models.loaded().items():
            if bundle is None:
                continue
            for d in cfg.detectors_for(profile):
                if d in bundle.detectors:
                    det = bundle.detectors[d]
                    detectors.setdefault(d, {})[profile] = {
                        "threshold": bundle.offsets()[d],
                        "kind": det.kind,
                        "fingerprint": bundle.fingerprint,
                    }
        llm_models = sorted(self._llm_models)
        note = ""
        if cfg.llm.backend == "none":
            note = (
                "No LLM judged this scan (llm.backend = 'none', the default): the flags come from "
                "the fast detectors alone. Add the embedded SmolLM2-135M with --llm local, or a "
                "capable model with --llm URL."
            )
        elif cfg.llm.backend in ("local", "llamacpp"):
            note = (
                "Judged by a small embedded model (SmolLM2-135M by default): it often gives the same "
                "label to normal and anomalous scenes; treat its verdicts as weak evidence and point "
                "llm.base_url at a capable OpenAI-compatible server for the paper's results."
            )
        return {
            "logscan_version": __version__,
            "root": str(self.root.resolve()),
            "out": str(self.out.resolve()),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "config": cfg.to_dict(),
            "detectors": detectors,
            "fused": {p: list(cfg.fused_for(p)) for p in cfg.profiles},
            "llm": {
                "backend": cfg.llm.backend,
                "models": llm_models,
                "cascade": cfg.cascade,
                **next(
                    ({"mode": m.capabilities()} for m in self._monitors.values()),
                    {},
                ),
                **({"breaker": self.summary.llm_breaker} if self.summary.llm_breaker else {}),
            },
            "llm_note": note,
            "models": self.models.describe_models() + llm_models,
            "rrd": dict(rrds),
            "logs": dict(logs_meta),
            "summary": self.summary.as_dict(),
        }


def _inside(path: Path, parent: Path | None) -> bool:
    if parent is None:
        return False
    try:
        path.resolve().relative_to(parent.resolve())
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------- API
def default_out(root: Path) -> Path:
    return Path("reports") / slug(Path(root).resolve().name)


def scan(
    path: Path | str,
    config: ScanConfig | Path | str | Mapping[str, Any] | None = None,
    *,
    out: Path | str | None = None,
    progress: Progress | None = None,
) -> Run:
    """Scan ``path`` (a log directory or one log) and return the :class:`Run`.

    ``config`` is a :class:`ScanConfig`, a path to ``logscan.toml``, or a mapping of
    dotted overrides (``{"llm.backend": "none", "rate_hz": 2.0}``).
    """
    root = Path(path)
    if not root.exists():
        raise ConfigError(f"{str(root)!r}: no such file or directory")
    if isinstance(config, ScanConfig):
        cfg = config
    elif isinstance(config, (str, Path)):
        cfg = load_config(Path(config))
    else:
        cfg = load_config(None, config)
    run_dir = Path(out) if out else default_out(root)
    if cfg.executor == "ray":  # optional extra: imported only when asked for
        from logscan.distributed import run_ray

        return run_ray(cfg, root, run_dir, progress=progress)
    return Scanner(cfg, root, run_dir, progress=progress).run()


__all__ = [
    "FrameRow",
    "Progress",
    "Run",
    "ScanSummary",
    "Scanner",
    "default_out",
    "description_from_json",
    "description_to_json",
    "log_id",
    "scan",
    "slug",
]
