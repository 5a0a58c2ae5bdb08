"""``scan_log``: one log through sample -> describe -> detect -> judge -> fuse -> intervals.

Pure of output concerns: frames stream to the given sinks (``on_frame``) and
the log's :class:`~logscan.pipeline.records.LogResult` comes back; which outputs
exist, and when a log is done, is the executor's business. Frames are streamed
in batches so memory does not grow with log length; every stage goes through
:func:`~logscan.pipeline.cached.cached_map`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan.coverage import (
    CoverageError,
    corrupt_warning,
    count_coverage,
    coverage_warnings,
    images_only_note,
)
from logscan.errors import LogReadError, LogscanError
from logscan.intervals import flag_reasons
from logscan.models import profile_of
from logscan.pipeline._batching import TRIM, batched
from logscan.pipeline.cached import cached_map
from logscan.pipeline.context import ScanContext
from logscan.pipeline.judging import judge_rows
from logscan.pipeline.outcomes import skip_of
from logscan.pipeline.policies import fuse_scored
from logscan.pipeline.records import (
    LogOutcome,
    LogResult,
    LogSkipped,
    LogStats,
    LogTally,
    ScoredFrame,
)
from logscan.pipeline.stages import (
    DescribeStage,
    DetectItem,
    DetectStage,
    FeatureStage,
)
from logscan.records import FrameResult, LogInfo, PerceptionLink, Reason, TopicInfo, Verdict

if TYPE_CHECKING:
    import numpy as np

    from logscan.detectors import DetectorBundle
    from logscan.outputs.sinks import OutputSink

log = logging.getLogger("logscan")


def cameras_of(ctx: ScanContext, info: LogInfo) -> list[TopicInfo]:
    """The camera topics of a log the scan samples (``scan.cameras``, else every camera)."""
    wanted = ctx.settings.cameras
    return [t for t in info.topics_with_role("camera") if not wanted or t.name in wanted]


class _LogScan:
    """One log's scan; :meth:`run` returns its result, :attr:`tally` holds what it did so far."""

    def __init__(
        self,
        ctx: ScanContext,
        path: Path,
        name: str,
        sinks: Sequence[OutputSink],
        window: tuple[int, int] | None = None,
    ) -> None:
        self.ctx, self.path, self.name, self.sinks = ctx, Path(path), name, tuple(sinks)
        self.tally = LogTally()
        #: The backbone features the last batch's image detectors computed (by backbone key).
        self._computed: dict[tuple[object, ...], dict[str, object]] = {}
        #: Only the frames of this time window (``sample_frames``): a Ray window task.
        self.window = window

    def run(self, first_interval_id: int = 0) -> LogResult:
        from logscan.describe import context_for
        from logscan.describe.coverage import vision_infos
        from logscan.intervals import build_intervals
        from logscan.logs import open_log

        ctx, s, name, tally = self.ctx, self.ctx.settings, self.name, self.tally
        if self.path.is_file() and self.path.stat().st_size == 0:
            raise LogSkipped("empty log", "empty log: the file has 0 bytes")
        with open_log(self.path) as lg:
            info: LogInfo = lg.info
            if info.errors:  # readable index, nothing decodable (an unsupported encoding)
                raise LogReadError(info.errors[0])
            tally.warnings.extend(f"{name}: {w}" for w in info.warnings)
            profile = profile_of(info) if s.profile == "auto" else s.profile
            cameras = cameras_of(ctx, info)
            if not cameras:
                raise skip_of(info, ctx.settings.cameras)
            expected = sum(
                max(1, int((t.end_ns - t.start_ns) / 1e9 * s.rate_hz) + 1)
                for t in cameras
                if t.start_ns is not None and t.end_ns is not None
            )
            ctx.progress.log_started(name, expected)
            context = context_for(lg, ctx.describer, info)
            links = self._links(context)
            ctx.progress.stage("detectors")
            bundle = ctx.bundle(profile)
            det_names = [
                d for d in s.detectors[profile] if bundle is not None and d in bundle.detectors
            ]
            describe = DescribeStage(ctx.describer, context)
            ctx.progress.stage("frames", expected)
            rows: list[ScoredFrame] = []
            corrupt: dict[str, int] = {}
            for cam in cameras:
                corrupt[cam.name] = self._sample(lg, cam.name, describe, bundle, det_names, rows)
            extra = self._coverage([c.name for c in cameras], rows, links, corrupt, bundle)
            infos = vision_infos(context)
            if infos:  # the perception pipeline that produced the descriptions, where logged
                extra["vision_info"] = infos
                tally.notes.extend(f"{name}: perception pipeline {i}" for i in infos)
            verdicts = judge_rows(self.ctx, self.tally, self.name, profile, bundle, rows)
            fused = self._fuse(profile, bundle, det_names, rows, verdicts)
            results, intervals = build_intervals(
                fused,
                max_gap_frames=s.max_gap_frames,
                min_frames=s.min_frames,
                first_id=first_interval_id,
            )
        counted = set(LogStats.counter_names())
        for r in results:
            state = r.description.state if r.description is not None else "no_source"
            if f"frames_{state}" in counted:
                tally.add(f"frames_{state}", 1)
        tally.add("frames", len(results))
        flagged = sum(r.fused_flag is True for r in results)
        unobserved = sum(r.fused_flag is None for r in results)
        tally.add("frames_flagged", flagged)
        tally.add("frames_unobserved", unobserved)
        tally.add("intervals", len(intervals))
        meta = {
            "format": info.format,
            "duration_s": info.duration_s,
            "profile": profile,
            "frames": len(results),
            "flagged": flagged,
            "unobserved": unobserved,
            "intervals": len(intervals),
            **extra,
        }
        monitor = ctx.monitor(profile)
        return LogResult(
            name=name,
            profile=profile,
            results=tuple(results),
            intervals=tuple(intervals),
            stats=tally.stats(),
            meta=meta,
            llm_mode=monitor.capabilities() if monitor is not None else None,
        )

    # -- per camera: sample, describe, detect, stream -------------------------------------
    def _sample(
        self,
        lg: Any,
        camera: str,
        describe: DescribeStage,
        bundle: DetectorBundle | None,
        det_names: Sequence[str],
        rows: list[ScoredFrame],
    ) -> int:
        from logscan.describe.base import history_ns
        from logscan.logs.sampling import SampleStats

        ctx, s, tally = self.ctx, self.ctx.settings, self.tally
        stats = SampleStats()
        if self.window is not None and (back := history_ns(ctx.describer)):
            lo = self.window[0]  # a window task: the describer sees what one pass showed it
            span = (max(0, lo - back), lo)
            prior = ctx.sampling.frames(lg, camera, window=span)
            cached_map(describe, list(prior), ctx.cache)
        stream = ctx.sampling.frames(lg, camera, stats=stats, window=self.window)
        for batch in batched(stream, s.batch_size):
            descs, count = cached_map(describe, batch, ctx.cache)
            tally.add("describe_computations", count.computed)
            items = [DetectItem(f, d) for f, d in zip(batch, descs, strict=True)]
            scores, why = self._detect(bundle, det_names, items)
            self._features(batch)
            for i, (frame, desc) in enumerate(zip(batch, descs, strict=True)):
                fs = {d: float(scores[d][i]) for d in scores}
                rs = {d: why[d][i] for d in why if why[d][i]}
                rows.append(ScoredFrame(frame.topic, frame.t_ns, frame.digest, desc, fs, rs))
                for sink in self.sinks:
                    sink.on_frame(self.name, frame, desc)
            ctx.progress.frames_done(len(batch))
            del batch, descs, scores, items
            if TRIM is not None:
                TRIM()
        tally.add("corrupt_frames", len(stats.corrupt))
        tally.notes.extend(stats.notes)  # a video camera's resolution change
        line = corrupt_warning(self.name, camera, stats.corrupt)
        if line:
            tally.warnings.append(line)
        return len(stats.corrupt)

    def _detect(
        self, bundle: DetectorBundle | None, names: Sequence[str], items: Sequence[DetectItem]
    ) -> tuple[dict[str, np.ndarray], dict[str, list[tuple[Reason, ...]]]]:
        """Every detector's scores of a batch (NaN where a detector did not score a frame)
        and, per detector and frame, its reasons where it flagged the frame. Text detectors
        score only observed descriptions: an unobserved frame (``unmatched`` / ``no_source``)
        gets NaN from them, never the score of an empty text.
        """
        import numpy as np

        out: dict[str, np.ndarray] = {}
        why: dict[str, list[tuple[Reason, ...]]] = {}
        if bundle is None or not names:
            return out, why
        for kind in ("image", "text"):
            dnames = [n for n in names if bundle.detectors[n].kind == kind]
            if not dnames:
                continue
            rows = [i for i, it in enumerate(items) if kind == "image" or it.description.observed]
            stage = DetectStage(bundle, kind, dnames)
            scored, count = cached_map(stage, [items[i] for i in rows], self.ctx.cache)
            self._computed = stage.computed
            self.tally.add("detector_computations", count.computed)
            self.tally.add("detector_cache_hits", count.hits)
            for j, n in enumerate(dnames):
                values = np.full(len(items), np.nan)
                values[rows] = [v[j][0] for v in scored]
                out[n] = values
                reasons: list[tuple[Reason, ...]] = [()] * len(items)
                for i, v in zip(rows, scored, strict=True):
                    reasons[i] = v[j][1]
                why[n] = reasons
        return out, why

    def _features(self, batch: Sequence[Any]) -> None:
        """Hand the batch's backbone features to the sinks that keep them: those the image
        detectors just computed with the same backbone, else cached, else computed here."""
        from logscan.outputs.sinks import FeatureSink

        takers = [s for s in self.sinks if isinstance(s, FeatureSink)]
        computed, self._computed = self._computed, {}
        if not takers:
            return
        from logscan.detectors.features import shared_extractor

        stage = FeatureStage(shared_extractor())
        stage.known = dict(computed.get(stage.backbone_key, {}))
        pooled, _ = cached_map(stage, list(batch), self.ctx.cache)
        for sink in takers:
            sink.on_features(self.name, batch, pooled)

    # -- coverage ---------------------------------------------------------------------------
    def _links(self, context: Any) -> dict[str, PerceptionLink]:
        """How the describer ties each camera to its perception."""
        out: dict[str, PerceptionLink] = {}
        for link in self.ctx.describer.links(context):
            out[link.camera] = link
            for w in link.warnings:
                self.tally.warnings.append(w if self.name in w else f"{self.name}: {w}")
        return out

    def _coverage(
        self,
        cameras: Sequence[str],
        rows: Sequence[ScoredFrame],
        links: dict[str, PerceptionLink],
        corrupt: dict[str, int],
        bundle: DetectorBundle | None,
    ) -> dict[str, Any]:
        """Description states per camera; warn (or, ``strict``, fail) below min coverage."""
        s, name = self.ctx.settings, self.name
        cov = count_coverage(cameras, ((r.topic, r.description) for r in rows), links, corrupt)
        extra: dict[str, Any] = {
            "corrupt_frames": sum(corrupt.values()),
            "cameras": {c: v.to_json() for c, v in cov.items()},
        }
        lines = coverage_warnings(name, cov, s.min_coverage)
        if lines and s.strict:
            raise CoverageError(
                f"strict coverage check failed: {lines[0].removeprefix(name + ': ')}"
            )
        self.tally.warnings.extend(lines)
        image_dets = [
            d
            for d, det in (bundle.detectors.items() if bundle is not None else ())
            if det.kind == "image"
        ]
        note = images_only_note(name, cov, image_dets)
        if note:
            self.tally.add("logs_images_only", 1)
            self.tally.notes.append(note)
            extra["judged_from"] = "images"
        return extra

    # -- fuse -------------------------------------------------------------------------------
    def _fuse(
        self,
        profile: str,
        bundle: DetectorBundle | None,
        det_names: Sequence[str],
        rows: Sequence[ScoredFrame],
        verdicts: Sequence[Verdict | None],
    ) -> list[FrameResult]:
        """One fused flag per frame over the fused detectors that observed it.

        For a ``no_source`` frame (a camera without perception) the profile's image
        detectors join the fused set, so a camera-only log is judged from its
        pixels; ``fused_flag`` is ``None`` (unobserved) where no fused detector
        observed the frame: an unmatched frame is never a fused ``False``.
        """
        s = self.ctx.settings
        fused_names = s.fused[profile]
        base = [d for d in fused_names if d in det_names or d == "llm"]
        dets = {d: bundle.detectors[d] for d in det_names} if bundle is not None else {}
        per_frame, flags = fuse_scored(
            self.ctx.fusion,
            [row.scores for row in rows],
            [row.description.state == "no_source" for row in rows],
            verdicts,
            dets,
            fused=base,
            known=[*det_names, *fused_names, "llm"],
        )
        return [
            FrameResult(
                log=self.name,
                topic=row.topic,
                t_ns=row.t_ns,
                digest=row.digest,
                description=row.description,
                scores=tuple(per_frame[i]),
                verdict=verdicts[i],
                fused_flag=flags[i],
                reasons=flag_reasons(row.reasons, per_frame[i], verdicts[i], row.description),
            )
            for i, row in enumerate(rows)
        ]


def scan_log(
    ctx: ScanContext,
    path: Path,
    sinks: Sequence[OutputSink] = (),
    *,
    name: str | None = None,
    first_interval_id: int = 0,
) -> LogResult:
    """Scan one log; frames stream to ``sinks``. Raises :class:`LogscanError` on a bad log."""
    return _LogScan(ctx, path, name or Path(path).name, sinks).run(first_interval_id)


def scan_one(
    ctx: ScanContext,
    path: Path,
    name: str,
    sinks: Sequence[OutputSink] = (),
    *,
    first_interval_id: int = 0,
    window: tuple[int, int] | None = None,
) -> LogOutcome:
    """:func:`scan_log` that never raises: a bad log becomes a one-line error, the batch goes on."""
    job = _LogScan(ctx, path, name, sinks, window)
    try:
        result = job.run(first_interval_id)
    except LogSkipped as skip:  # nothing to scan: a stated reason, not a failure
        ctx.progress.log_skipped(name, skip.reason)
        return LogOutcome.skipped(name, skip, job.tally.stats())
    except LogscanError as err:
        ctx.progress.log_finished(name, str(err))
        return LogOutcome(name, None, str(err), job.tally.stats())
    except Exception as err:  # one bad log never stops the batch
        log.exception("unexpected error scanning %s", name)
        ctx.progress.log_finished(name, str(err))
        return LogOutcome(name, None, f"unexpected {type(err).__name__}: {err}", job.tally.stats())
    ctx.progress.log_finished(name, None)
    return LogOutcome(name, result, None, result.stats)


__all__ = ["cameras_of", "scan_log", "scan_one"]
