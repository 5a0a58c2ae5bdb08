"""The layout of logscan's rerun recordings: entity names, the timeline, the blueprint."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import rerun.blueprint as rrb

from logscan.outputs._names import topic_entity

TIMELINE = "ros_time"
LOG_ENTITY = "log"
EVENTS_ENTITY = "events"


def camera_entity(topic: str) -> str:
    return f"camera/{topic_entity(topic)}"


def heat_entity(topic: str) -> str:
    return f"heat/{topic_entity(topic)}"


def default_blueprint(
    topics: Sequence[str] = (),
    detectors: Mapping[str, Sequence[str]] | None = None,
    *,
    select: tuple[int, int] | None = None,
    heat: Sequence[str] = (),
) -> rrb.Blueprint:
    """The recordings' layout: cameras | score and flag plots | description, LLM text, intervals.

    With ``topics`` (and, per topic, its ``detectors``) every camera and detector
    gets its own view; without them (e.g. ``logscan view`` on any recording) the
    views are rooted at the top-level entities and show whatever is there.
    ``select`` (start, end ns; the first flagged interval) opens the time panel paused
    on that range, looping over it. A topic in ``heat`` gets its heat-map view under
    its camera's.
    """
    panel: list[rrb.TimePanel] = []
    if select is not None:
        panel.append(
            rrb.TimePanel(
                timeline=TIMELINE,
                play_state="paused",
                loop_mode="selection",
                time_selection=rrb.components.AbsoluteTimeRange(int(select[0]), int(select[1])),
            )
        )
    detectors = detectors or {}
    if not topics:
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="camera", name="camera"),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="scores", name="scores vs thresholds"),
                    rrb.TimeSeriesView(origin="flags", name="flags and intervals"),
                ),
                rrb.Vertical(
                    rrb.TextDocumentView(origin="text", name="description and LLM reasoning"),
                    rrb.TextLogView(origin=EVENTS_ENTITY, name="intervals"),
                ),
                column_shares=[2, 2, 1.4],
            ),
            collapse_panels=False,
        )
    cams: list[rrb.View] = []
    for tp in topics:
        cams.append(rrb.Spatial2DView(origin=camera_entity(tp), name=tp))
        if tp in heat:
            cams.append(
                rrb.Spatial2DView(origin=heat_entity(tp), name=f"{tp} reconstruction error")
            )
    plots: list[rrb.View] = []
    texts: list[rrb.View] = []
    for tp in topics:
        t = topic_entity(tp)
        prefix = f"{tp}: " if len(topics) > 1 else ""
        plots += [
            rrb.TimeSeriesView(origin=f"scores/{t}/{d}", name=f"{prefix}{d} score vs threshold")
            for d in detectors.get(tp, [])
        ]
        plots.append(rrb.TimeSeriesView(origin=f"flags/{t}", name=f"{prefix}flags and intervals"))
        texts += [
            rrb.TextDocumentView(origin=f"text/{t}/description", name=f"{prefix}description"),
            rrb.TextDocumentView(origin=f"text/{t}/llm", name=f"{prefix}LLM reasoning"),
            rrb.TextLogView(origin=f"text/{t}/reasons", name=f"{prefix}why flagged"),
        ]
    texts.append(rrb.TextLogView(origin=EVENTS_ENTITY, name="intervals"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*cams),
            rrb.Vertical(*plots),
            rrb.Vertical(*texts),
            column_shares=[2, 2, 1.4],
        ),
        *panel,
        collapse_panels=False,
    )


__all__ = [
    "EVENTS_ENTITY",
    "LOG_ENTITY",
    "TIMELINE",
    "camera_entity",
    "default_blueprint",
    "heat_entity",
]
