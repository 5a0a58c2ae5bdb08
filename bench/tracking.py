"""How well the relations stage's tracker associates detections where a stack logs no ids.

On every driving log of the corpora that logs track ids, the logged ids are removed and the
relations stage (``[describe.relations]`` defaults) associates the detections itself; the
logged ids then score it, like a MOT benchmark's identity metrics:

* **switches**: links (an associated track seen again in the next described frame) whose
  logged id is not the one the track held before: the tracker followed another object;
* **fragments**: how many associated tracks a logged track was split into, less one each.

Beside the tracker, the baseline measured in the same run: the same association (class,
IoU and centre distance, Hungarian assignment) looking for each track at its last box, not
where its velocity or the ego motion would carry it. Prints both and their ratio.

Usage: ``python bench/tracking.py [--corpus DIR ...]`` (default: ``sample_logs``; the
evaluation corpora of ``tools/evalgen`` hold the busy junctions).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from logscan.describe import DescribeContext, context_for, make_describer
from logscan.describe.relations import RelationsDescriber
from logscan.describe.tracking import TrackState
from logscan.logs import find_logs, open_log, sample_frames
from logscan.records import Frame, SceneDescription


@dataclass
class Score:
    links: int = 0
    switches: int = 0
    fragments: int = 0
    tracks: int = 0

    def add(self, other: Score) -> None:
        for k in ("links", "switches", "fragments", "tracks"):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    @property
    def switch_rate(self) -> float:
        return self.switches / self.links if self.links else 0.0


def _read(path: Path) -> tuple[list[Frame], list[SceneDescription], DescribeContext] | None:
    source = make_describer("annotations")
    with open_log(path) as lg:
        if lg.info.topics_with_role("task"):
            return None  # a table top: no motion to track
        cams = lg.info.topics_with_role("camera")
        if not cams:
            return None
        frames = list(sample_frames(lg, cams[0].name, rate_hz=2.0))
        descs = source.describe(frames, context_for(lg, source))
        info = lg.info
    if not any(o.track_id for d in descs for o in d.objects):
        return None
    return frames, descs, DescribeContext(info)


def associate_log(
    frames: Sequence[Frame],
    descs: Sequence[SceneDescription],
    context: DescribeContext,
    predict: bool,
) -> Score:
    """The tracker's identity scores on one log (``predict=False``: the baseline)."""
    stage = RelationsDescriber(make_describer("annotations"))
    truth = [[o.track_id for o in d.objects] for d in descs]
    stripped = [
        replace(d, objects=tuple(replace(o, track_id=None) for o in d.objects)) for d in descs
    ]
    out: list[SceneDescription] = []
    for f, d in zip(frames, stripped, strict=True):
        out += stage.relate([f], [d], context)
        if not predict:  # forget velocities and the ego motion: look for each at its last box
            for key, state in context.memo.items():
                if isinstance(state, TrackState) and key[1] == "tracks":
                    state.velocity.clear()
                    state.ego_rate = None
    score = Score()
    held: dict[str, str] = {}
    split: dict[str, set[str]] = {}
    for d, ids in zip(out, truth, strict=True):
        for o, logged in zip(d.objects, ids, strict=True):
            if o.box is None or not logged or not o.track_id:
                continue
            if o.track_id in held:
                score.links += 1
                score.switches += held[o.track_id] != logged
            held[o.track_id] = logged
            split.setdefault(logged, set()).add(o.track_id)
    score.tracks = len(split)
    score.fragments = sum(len(v) - 1 for v in split.values())
    return score


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, action="append", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    corpora = args.corpus or [Path("sample_logs")]
    totals = {"tracker": Score(), "baseline": Score()}
    rows = []
    for root in corpora:
        for path in find_logs(root):
            got = _read(path)
            if got is None:
                continue
            frames, descs, _ctx = got
            got_scores = {
                name: associate_log(frames, descs, DescribeContext(_ctx.info), predict)
                for name, predict in (("tracker", True), ("baseline", False))
            }
            for name, s in got_scores.items():
                totals[name].add(s)
            rows.append({"log": str(path), **{k: vars(v) for k, v in got_scores.items()}})
            t_s, b_s = got_scores["tracker"], got_scores["baseline"]
            print(
                f"{path}: switches {t_s.switches} (baseline {b_s.switches}) of {t_s.links} links",
                file=sys.stderr,
            )
    if not rows:
        sys.exit("no driving log with logged track ids in " + ", ".join(map(str, corpora)))
    t, b = totals["tracker"], totals["baseline"]
    print(f"{len(rows)} logs with logged track ids, ids removed and associated")
    print(f"{'':10s} {'links':>7s} {'switches':>9s} {'rate':>7s} {'fragments':>10s} {'tracks':>7s}")
    for name, s in totals.items():
        print(
            f"{name:10s} {s.links:7d} {s.switches:9d} {s.switch_rate:7.2%} "
            f"{s.fragments:10d} {s.tracks:7d}"
        )
    ratio = b.switches / t.switches if t.switches else float("inf")
    frag = b.fragments / t.fragments if t.fragments else float("inf")
    print(f"baseline / tracker: switches x{ratio:.2f}, fragments x{frag:.2f}")
    if args.json:
        args.json.write_text(
            json.dumps({"logs": rows, "totals": {k: vars(v) for k, v in totals.items()}}, indent=1)
        )


if __name__ == "__main__":
    main()
