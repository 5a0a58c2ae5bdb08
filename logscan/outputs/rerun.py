"""One rerun ``.rrd`` recording per log: frames, boxes, text, scores, intervals.

:class:`RecordingWriter` streams frames into the recording as the scan sees
them (memory does not grow with log length) and adds the per-frame detector
scores, flags and intervals at the end as columns. Everything sits on a
``ros_time`` timestamp timeline in log time. The file is written to a temporary
path beside the target and renamed on :meth:`RecordingWriter.finish`, so a
reader never sees half a recording. No global rerun state is used.

Entity layout (``<t>`` is the topic as one path segment, ``<d>`` a detector)::

    log                           static TextDocument: which log this is
    camera/<t>/image              EncodedImage per sampled frame (image cameras; a video
                                  camera whose codec rerun cannot carry)
    camera/<t>/video              VideoStream: a video camera's own packets at full rate, with
                                  its codec (no re-encoding; :meth:`RecordingWriter.add_video`)
    camera/<t>/boxes              Boxes2D with the description's labels
    text/<t>/description          TextDocument: the scene description
    text/<t>/llm                  TextDocument: the LLM verdict and reasoning (at add_frame
                                  when known then, else from the results at finish)
    scores/<t>/<d>/score          Scalars (send_columns)
    scores/<t>/<d>/threshold      Scalars, the detector's threshold
    flags/<t>/<d>                 Scalars 0/1 per detector flag
    flags/<t>/fused               Scalars 0/1, the fused flag (only frames a fused detector observed)
    flags/<t>/unobserved          Scalars 1, grey, at frames no fused detector observed
    camera/<t>/boxes              (at unobserved frames: one grey box over the whole image, labelled why)
    flags/<t>/interval            Scalars 0/1, inside a flagged interval
    text/<t>/reasons              TextLog, one entry per flagged frame: why each detector
                                  (and the LLM) flagged it
    camera/<t>/reason_boxes       Boxes2D, magenta: the box of the object a reason names
                                  (cleared at the next frame without one)
    heat/<t>                      Image: the autoencoder's reconstruction-error heat map of a
                                  flagged frame (a reason's coarse grid, "jet" colours,
                                  scaled onto the frame's pixels by a Transform3D), in its own
                                  view beside the camera: rerun 0.41 draws an RGBA image laid
                                  over a JPEG frame opaque (seen with llvmpipe), so it is not
                                  an overlay there as on the thumbnails; cleared at the next
                                  frame without one
    events                        TextLog, one entry per interval at its start
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import rerun as rr

from logscan._io import atomic_path
from logscan.errors import OutputError
from logscan.fuse import LLM_DETECTOR
from logscan.outputs._names import topic_entity
from logscan.outputs.blueprint import (
    EVENTS_ENTITY,
    LOG_ENTITY,
    TIMELINE,
    camera_entity,
    default_blueprint,
    heat_entity,
)
from logscan.outputs.tables import frame_scores
from logscan.outputs.thumbs import encode_jpeg, heat_layer
from logscan.records import Frame, FrameResult, Interval, SceneDescription, Verdict

_OK = (60, 180, 75)
_BAD = (230, 50, 50)
_GREY = (150, 150, 150)
#: The box a reason names: distinct from the description's boxes (green/red).
_REASON = (255, 0, 255)
#: logscan's video codec -> rerun's ``VideoCodec`` member (rerun 0.41: AV1, H264, H265, VP8, VP9).
_VIDEO_CODECS = {"h264": "H264", "h265": "H265", "av1": "AV1", "vp9": "VP9"}
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (23, 190, 207), (188, 189, 34)]  # fmt: skip


def video_codec(codec: str | None) -> rr.VideoCodec | None:
    """rerun's codec for a video camera's codec, or None where rerun cannot carry it."""
    name = _VIDEO_CODECS.get(codec or "")
    return getattr(rr.VideoCodec, name, None) if name else None


def _ts(t_ns: int) -> np.datetime64:
    return np.datetime64(int(t_ns), "ns")


def _description_text(description: SceneDescription | None) -> str:
    if description is None:
        return "(no description for this frame)"
    lines = [f"{k}: {v}" for k, v in sorted(description.context.items())]
    if description.state == "unmatched":
        body = f"UNOBSERVED: no message of {description.topic or 'the perception topic'} matched this frame"
    elif description.state == "no_source":
        body = "UNOBSERVED: the log has no perception for this camera (judged from images only)"
    else:
        body = description.text or "(observed: an empty scene)"
    head = f"source: {description.source}"
    if description.topic:
        head += f" ({description.topic})"
    return "\n".join([head, f"state: {description.state}", *lines, "", body])


def _verdict_text(verdict: Verdict | None) -> str:
    if verdict is None:
        return "(the LLM was not asked about this frame)"
    score = "n/a" if verdict.score is None else f"{verdict.score:.3f}"
    lines = [
        f"verdict: {verdict.label} (score {score})",
        f"model: {verdict.backend} {verdict.model}".rstrip(),
    ]
    if verdict.error:
        lines.append(f"error: {verdict.error}")
    for o in verdict.objects:
        lines.append(f"{'ANOMALY' if o.anomaly else 'normal'} - {o.object}: {o.reasoning}")
    return "\n".join(lines)


class RecordingWriter:
    """Write one log's ``.rrd``; use as a context manager, call :meth:`finish` at the end.

    Only :meth:`finish` makes the file appear at ``path``: leaving the context
    without it (an exception, an interrupted scan) removes the temporary file.

    ``log_name`` must equal ``FrameResult.log`` of the results passed to
    :meth:`finish`. ``recording_id`` must be unique per recording (recordings
    that share one are merged by the viewer).
    """

    def __init__(
        self, path: Path, *, log_name: str, recording_id: str, application_id: str = "logscan"
    ) -> None:
        self.path = Path(path)
        self.log_name = log_name
        self.recording_id = recording_id
        self.application_id = application_id
        self.n_frames = 0
        self._topics: dict[str, None] = {}
        self._sizes: dict[str, tuple[int, int]] = {}
        self._judged: set[tuple[str, int]] = set()
        #: Video cameras whose packets the recording carries (topic -> codec).
        self.videos: dict[str, str] = {}
        self._stack: contextlib.ExitStack | None = None
        self._rec: rr.RecordingStream | None = None
        self._finished = False

    # -- lifecycle ------------------------------------------------------------
    def __enter__(self) -> RecordingWriter:
        stack = contextlib.ExitStack()
        tmp = stack.enter_context(atomic_path(self.path))
        try:
            rec = rr.RecordingStream(self.application_id, recording_id=self.recording_id)
            rec.save(tmp)
            rec.send_recording_name(self.log_name)
            rec.log(LOG_ENTITY, rr.TextDocument(f"log: {self.log_name}"), static=True)
        except Exception as err:
            stack.close()
            raise OutputError(f"{str(self.path)!r}: cannot start rerun recording: {err}") from err
        self._stack, self._rec = stack, rec
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Only finish() commits: leaving without it (an error, an interrupted scan)
        # drops the temporary file and keeps any previous recording at ``path``.
        if self._rec is not None:
            self._rec.disconnect()
            self._rec = None
        if self._stack is not None:
            stack, self._stack = self._stack, None
            stack.__exit__(exc_type or OutputError, exc, tb)

    def _stream(self) -> rr.RecordingStream:
        if self._rec is None or self._finished:
            raise OutputError(
                f"{str(self.path)!r}: recording is not open (use it as a context manager)"
            )
        return self._rec

    # -- per frame ------------------------------------------------------------
    def add_frame(
        self, frame: Frame, description: SceneDescription | None, verdict: Verdict | None
    ) -> None:
        """Log one sampled frame with its boxes, description and LLM verdict."""
        rec = self._stream()
        self._topics.setdefault(frame.topic, None)
        self._sizes[frame.topic] = (frame.width, frame.height)
        base = camera_entity(frame.topic)
        t = topic_entity(frame.topic)
        rec.set_time(TIMELINE, timestamp=_ts(frame.t_ns))
        if frame.encoded is None and video_codec(frame.encoded_format) is not None:
            self.videos[frame.topic] = str(frame.encoded_format)  # add_video logs the picture
        else:
            if frame.encoded is not None and frame.encoded_format in ("jpeg", "png"):
                blob, media = frame.encoded, f"image/{frame.encoded_format}"
            else:
                blob, media = encode_jpeg(frame.image, quality=90), "image/jpeg"
            rec.log(f"{base}/image", rr.EncodedImage(contents=blob, media_type=media))
        boxed = [o for o in (description.objects if description else ()) if o.box is not None]
        flagged = {o.object for o in verdict.objects if o.anomaly} if verdict else set()
        if description is not None and not description.observed:
            why = "no perception matched" if description.state == "unmatched" else "no perception"
            rec.log(
                f"{base}/boxes",
                rr.Boxes2D(
                    array=np.array([[0, 0, frame.width, frame.height]], dtype=np.float32),
                    array_format=rr.Box2DFormat.XYXY,
                    labels=[f"unobserved: {why}"],
                    colors=[_GREY],
                    show_labels=True,
                ),
            )
        else:
            self._log_boxes(rec, base, boxed, flagged)
        rec.log(f"text/{t}/description", rr.TextDocument(_description_text(description)))
        if verdict is not None:  # else finish() logs the verdict the scan reached later
            rec.log(f"text/{t}/llm", rr.TextDocument(_verdict_text(verdict)))
            self._judged.add((frame.topic, frame.t_ns))
        self.n_frames += 1

    def add_video(self, topic: str, blocks: Iterable[Any]) -> int:
        """Log a video camera's packets (blocks with ``times``, ``packets``, ``keyframes``)
        as a ``VideoStream`` of its codec at ``camera/<t>/video``; the number logged."""
        rec = self._stream()
        codec = video_codec(self.videos.get(topic))
        if codec is None:
            raise OutputError(f"{str(self.path)!r}: no video stream of {topic!r} to carry")
        entity = f"{camera_entity(topic)}/video"
        rec.log(entity, rr.VideoStream(codec=codec), static=True)
        n = 0
        for blk in blocks:
            stamps = np.asarray(blk.times, dtype=np.int64).astype("datetime64[ns]")
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(TIMELINE, timestamp=stamps)],
                columns=rr.VideoStream.columns(sample=blk.packets, is_keyframe=blk.keyframes),
            )
            n += len(blk.packets)
        return n

    @staticmethod
    def _log_boxes(rec: rr.RecordingStream, base: str, boxed: list, flagged: set) -> None:
        rec.log(
            f"{base}/boxes",
            rr.Boxes2D(
                array=np.array([o.box for o in boxed], dtype=np.float32).reshape(-1, 4),
                array_format=rr.Box2DFormat.XYXY,
                labels=[o.phrase for o in boxed],
                colors=[_BAD if o.phrase in flagged or o.label in flagged else _OK for o in boxed],
                show_labels=True,
            ),
        )

    # -- at the end -------------------------------------------------------------
    def finish(self, results: Sequence[FrameResult], intervals: Sequence[Interval]) -> None:
        """Add scores, thresholds, flags and intervals, send the blueprint and close the file."""
        rec = self._stream()
        mine = [r for r in results if r.log == self.log_name]
        if results and not mine:
            raise OutputError(
                f"{str(self.path)!r}: none of {len(results)} results belong to log {self.log_name!r}"
            )
        spans = [i for i in intervals if i.log == self.log_name]
        by_topic: dict[str, list[FrameResult]] = {}
        for r in sorted(mine, key=lambda r: r.t_ns):
            by_topic.setdefault(r.topic, []).append(r)
            self._topics.setdefault(r.topic, None)
        detectors: dict[str, list[str]] = {}
        heat: list[str] = []
        for topic, rows in by_topic.items():
            detectors[topic] = self._log_series(
                rec, topic, rows, [i for i in spans if i.topic == topic]
            )
            if self._log_reasons(rec, topic, rows):
                heat.append(topic)
        for iv in sorted(spans, key=lambda i: (i.start_ns, i.id)):
            rec.set_time(TIMELINE, timestamp=_ts(iv.start_ns))
            reasons = "; ".join(r.text for r in iv.reasons) if iv.reasons else "no reasons"
            rec.log(
                EVENTS_ENTITY,
                rr.TextLog(
                    f"interval {iv.key} on {iv.topic}: {iv.duration_s:.1f} s, {iv.n_frames} frames, "
                    f"detectors {', '.join(iv.detectors) or '-'}, peak {iv.peak_score:.2f}; {reasons}",
                    level="WARN",
                ),
            )
        first = min(spans, key=lambda i: (i.start_ns, i.id)) if spans else None
        bp = default_blueprint(
            list(self._topics),
            detectors,
            select=None if first is None else (first.start_ns, first.end_ns),
            heat=heat,
        )
        rec.send_blueprint(bp, make_active=True, make_default=True)
        rec.flush()
        rec.disconnect()
        self._rec = None
        self._finished = True
        if self._stack is not None:
            stack, self._stack = self._stack, None
            stack.close()  # fsync + rename over the target

    def _log_reasons(self, rec: rr.RecordingStream, topic: str, rows: list[FrameResult]) -> bool:
        """Per frame with reasons: a text log entry, the boxes its reasons name and the heat
        map one carries. True when some frame had a heat map."""
        t, base = topic_entity(topic), camera_entity(topic)
        boxed_before = heat_before = any_heat = False
        for r in rows:
            heat = [x.heatmap for x in r.reasons if x.heatmap is not None]
            rec.set_time(TIMELINE, timestamp=_ts(r.t_ns))
            if heat and topic in self._sizes:
                self._log_heat(rec, heat_entity(topic), heat[0], self._sizes[topic])
                heat_before = any_heat = True
            elif heat_before:
                rec.log(heat_entity(topic), rr.Clear(recursive=False))
                heat_before = False
            if r.reasons:
                lines = [f"{x.detector}: {x.text}" if x.detector else x.text for x in r.reasons]
                level = "WARN" if r.fused_flag else "INFO"
                rec.log(f"text/{t}/reasons", rr.TextLog("\n".join(lines), level=level))
            named = {(x.detector, x.box): x for x in r.reasons if x.box is not None}
            if named:
                rec.log(
                    f"{base}/reason_boxes",
                    rr.Boxes2D(
                        array=np.array([b for _, b in named], dtype=np.float32).reshape(-1, 4),
                        array_format=rr.Box2DFormat.XYXY,
                        labels=[
                            f"{x.detector}: {x.phrase or 'largest contribution'}"
                            for x in named.values()
                        ],
                        colors=[_REASON] * len(named),
                        radii=2.5,
                        show_labels=True,
                    ),
                )
                boxed_before = True
            elif boxed_before:
                rec.log(f"{base}/reason_boxes", rr.Clear(recursive=False))
                boxed_before = False
        return any_heat

    @staticmethod
    def _log_heat(
        rec: rr.RecordingStream, entity: str, heat: np.ndarray, size: tuple[int, int]
    ) -> None:
        """The coarse heat grid as a small image, scaled onto the frame's pixels."""
        gh, gw = heat.shape
        rgb, _ = heat_layer(heat, gw, gh)
        rec.log(entity, rr.Transform3D(scale=[size[0] / gw, size[1] / gh, 1.0]))
        rec.log(entity, rr.Image(rgb, color_model="RGB", magnification_filter="Linear"))

    def _log_series(
        self, rec: rr.RecordingStream, topic: str, rows: list[FrameResult], spans: list[Interval]
    ) -> list[str]:
        t = topic_entity(topic)
        times = np.array([_ts(r.t_ns) for r in rows])
        per_det: dict[str, list[tuple[int, float, float, bool]]] = {}
        for k, r in enumerate(rows):
            for s in frame_scores(r):
                per_det.setdefault(s.detector, []).append((k, s.score, s.threshold, s.flag))
        names = sorted(per_det, key=lambda d: (d == LLM_DETECTOR, d))
        for j, d in enumerate(names):
            color = _PALETTE[j % len(_PALETTE)]
            pts = [p for p in per_det[d] if not math.isnan(p[1])]
            idx = np.array([p[0] for p in pts], dtype=np.int64)
            col = [rr.TimeColumn(TIMELINE, timestamp=times[idx])]
            base = f"scores/{t}/{d}"
            rec.log(
                f"{base}/score",
                rr.SeriesLines(names=f"{d} score", colors=color, widths=2.0),
                static=True,
            )
            rec.log(f"{base}/threshold", rr.SeriesLines(names=f"{d} threshold", colors=(128, 128, 128), widths=1.0), static=True)  # fmt: skip
            rec.send_columns(
                f"{base}/score",
                indexes=col,
                columns=rr.Scalars.columns(scalars=[p[1] for p in pts]),
            )
            rec.send_columns(f"{base}/threshold", indexes=col, columns=rr.Scalars.columns(scalars=[p[2] for p in pts]))  # fmt: skip
            fidx = np.array([p[0] for p in per_det[d]], dtype=np.int64)
            rec.log(f"flags/{t}/{d}", rr.SeriesLines(names=f"{d} flag", colors=color), static=True)
            rec.send_columns(
                f"flags/{t}/{d}",
                indexes=[rr.TimeColumn(TIMELINE, timestamp=times[fidx])],
                columns=rr.Scalars.columns(scalars=[float(p[3]) for p in per_det[d]]),
            )
        all_idx = [rr.TimeColumn(TIMELINE, timestamp=times)]
        late = [r for r in rows if (topic, r.t_ns) not in self._judged]
        if late:
            rec.send_columns(
                f"text/{t}/llm",
                indexes=[rr.TimeColumn(TIMELINE, timestamp=[_ts(r.t_ns) for r in late])],
                columns=rr.TextDocument.columns(text=[_verdict_text(r.verdict) for r in late]),
            )
        inside = [float(any(i.start_ns <= r.t_ns <= i.end_ns for i in spans)) for r in rows]
        rec.log(
            f"flags/{t}/fused",
            rr.SeriesLines(names="fused flag", colors=_BAD, widths=2.0),
            static=True,
        )
        seen = [k for k, r in enumerate(rows) if r.fused_flag is not None]
        unseen = [k for k, r in enumerate(rows) if r.fused_flag is None]
        rec.send_columns(
            f"flags/{t}/fused",
            indexes=[rr.TimeColumn(TIMELINE, timestamp=times[np.array(seen, dtype=np.int64)])],
            columns=rr.Scalars.columns(scalars=[float(bool(rows[k].fused_flag)) for k in seen]),
        )
        if unseen:
            rec.log(
                f"flags/{t}/unobserved",
                rr.SeriesPoints(
                    names="unobserved", colors=_GREY, markers="square", marker_sizes=3.0
                ),
                static=True,
            )
            rec.send_columns(
                f"flags/{t}/unobserved",
                indexes=[
                    rr.TimeColumn(TIMELINE, timestamp=times[np.array(unseen, dtype=np.int64)])
                ],
                columns=rr.Scalars.columns(scalars=[0.5] * len(unseen)),
            )
        rec.log(f"flags/{t}/interval", rr.SeriesLines(names="in interval", colors=(250, 190, 40), widths=3.0), static=True)  # fmt: skip
        rec.send_columns(
            f"flags/{t}/interval", indexes=all_idx, columns=rr.Scalars.columns(scalars=inside)
        )
        return names


__all__ = [
    "EVENTS_ENTITY",
    "LOG_ENTITY",
    "TIMELINE",
    "RecordingWriter",
    "camera_entity",
    "default_blueprint",
    "video_codec",
]
