"""Quality of every detector, and of the fused flag, under the paper's protocol.

For each corpus (``sample_logs/`` and the independent ``eval_logs/`` of
``tools/evalgen``) fits one bundle per domain on the corpus's fitting split only
(``SPLIT.json``'s ``fit`` list, else ``nominal/``; calibration split by log),
scores every evaluated log at 2 Hz from its logged perception and reports, per
detector and for the fused flag a user gets (``[fusion]`` defaults, the profile's
fused detectors without the LLM, which is off by default):

* driving: TPR = anomaly intervals with at least one flagged 2 Hz step / all
  intervals; TNR = unflagged steps / all steps outside anomaly intervals;
* manipulation: the fraction of semantic- and of neutral-distractor episodes
  with a flagged step (semantic: while the distractor is in view, the ground-truth
  interval; neutral: anywhere in the episode), plus the step false-positive rate
  of baseline episodes;
* AUROC of each detector's raw score, per step: anomalous steps (in an interval)
  against the others (driving: steps outside intervals; manipulation: every step
  of neutral and baseline episodes).

Beside the configured fusion, three candidate fusions of every fitted detector of the
domain, none of them tuned on labels: ``any`` (a detector flags), ``2of`` (two do) and
``fisher`` (a one-class combination fitted on nominal data only: each detector's score
becomes its p-value among the held-out nominal scores its threshold came from, and
Fisher's statistic -2 sum(log p) is flagged above the chi-squared 95 % quantile with 2k
degrees of freedom; its AUROC is that of the statistic).

With ``--llm local|llamacpp`` the embedded LLM (SmolLM2-135M) judges every evaluated
step too, per scene (``llm``) and per object (``llm:object``: each object alone, the
step scored by its most anomalous object), each distinct prompt once, and gets two
rows: its label as fusion reads it and the AUROC of its P(anomaly), beside the detectors.

Usage: ``python bench/detector_quality.py [--corpus sample_logs --corpus eval_logs] [--llm llamacpp] [--json out.json]``.
Tune on the development corpus (``logscan_evalgen --corpus dev``), report on ``eval_logs``.
Reads ground truth only here, never inside a detector; nothing is tuned on the evaluated split.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from logscan._io import atomic_write_text
from logscan.describe import DescribeContext, make_describer
from logscan.detectors import DetectorBundle, fit_bundle
from logscan.detectors.registry import get_detector
from logscan.logs import find_logs, open_log, sample_frames
from logscan.records import Message, SceneDescription

DETECTORS = (
    "mahalanobis",
    "autoencoder",
    "scod",
    "embedding",
    "combination",
    "state",
    "resemblance",
)
MAX_WIDTH = 320


@dataclass
class LogData:
    rel: str
    domain: str
    images: list[np.ndarray] = field(default_factory=list)
    descriptions: list[SceneDescription] = field(default_factory=list)
    t_ns: list[int] = field(default_factory=list)


def _shrink(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    if w <= MAX_WIDTH:
        return img
    return cv2.resize(img, (MAX_WIDTH, round(h * MAX_WIDTH / w)), interpolation=cv2.INTER_AREA)


def read_log(path: Path, root: Path, describer_name: str = "relations") -> LogData:
    """Sample the first camera at 2 Hz and describe it from the logged perception."""
    describer = make_describer("annotations")
    if describer_name == "relations":
        from logscan.describe.relations import RelationsDescriber

        describer = RelationsDescriber(describer)
    with open_log(path) as lg:
        info = lg.info
        domain = "manipulation" if info.topics_with_role("task") else "driving"
        small = [t.name for t in info.topics if t.role in ("perception", "task", "scene")]
        messages: dict[str, list[Message]] = {t: [] for t in small}
        for msg in lg.messages(topics=small):
            messages[msg.topic].append(msg)
        data = LogData(str(path.relative_to(root)), domain)
        cams = info.topics_with_role("camera")
        if not cams:
            return data
        frames = list(sample_frames(lg, cams[0].name, rate_hz=2.0))
        descs = describer.describe(frames, DescribeContext(info=info, messages=messages))
        for f, d in zip(frames, descs, strict=True):
            data.images.append(_shrink(f.image))
            data.descriptions.append(d)
            data.t_ns.append(f.t_ns)
    return data


def _in_intervals(t: Sequence[int], intervals: Sequence[Sequence[int]]) -> np.ndarray:
    t_arr = np.asarray(t, dtype=np.int64)
    inside = np.zeros(len(t_arr), dtype=bool)
    for a, b in intervals:
        inside |= (t_arr >= a) & (t_arr <= b)
    return inside


def split_of(root: Path, logs: Sequence[LogData]) -> tuple[set[str], set[str]]:
    """(fit, eval) relative paths: ``SPLIT.json`` where the corpus has one, else ``nominal/``."""
    split_file = root / "SPLIT.json"
    if split_file.is_file():
        split = json.loads(split_file.read_text())
        return set(split["fit"]), set(split["eval"])
    fit = {x.rel for x in logs if x.rel.startswith("nominal/")}
    return fit, {x.rel for x in logs} - fit


def auroc(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """Probability that a positive outscores a negative (ties count half); NaNs dropped."""
    pos, neg = pos[np.isfinite(pos)], neg[np.isfinite(neg)]
    if pos.size == 0 or neg.size == 0:
        return None
    allv = np.concatenate([pos, neg])
    order = np.argsort(allv, kind="mergesort")
    ranks = np.empty(allv.size, dtype=np.float64)
    sorted_v = allv[order]
    i = 0
    while i < allv.size:  # average ranks over ties
        j = i
        while j + 1 < allv.size and sorted_v[j + 1] == sorted_v[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    r_pos = ranks[: pos.size].sum()
    return round(float((r_pos - pos.size * (pos.size + 1) / 2) / (pos.size * neg.size)), 3)


#: ``--fused``: the detectors fused per domain instead of the configured defaults.
FUSED_OVERRIDE: dict[str, tuple[str, ...]] = {}


def fused_flags(
    bundle: DetectorBundle, x: LogData, s: dict[str, np.ndarray], domain: str
) -> np.ndarray:
    """The fused flag of every step, as a scan fuses it (unobserved steps count as not flagged)."""
    from logscan.config import ScanConfig
    from logscan.pipeline.policies import fuse_scored

    cfg = ScanConfig()
    fused = [d for d in ScanConfigFused(domain) if d in bundle.detectors]
    rows = [{n: float(v[i]) for n, v in s.items()} for i in range(len(x.t_ns))]
    no_source = [d.state == "no_source" for d in x.descriptions]
    _, flags = fuse_scored(
        cfg.fusion,
        rows,
        no_source,
        [None] * len(rows),
        bundle.detectors,
        fused=fused,
        known=list(bundle.detectors),
    )
    return np.array([bool(f) for f in flags], dtype=bool)


def _judge(backend: object, domain: str, descs: Sequence[SceneDescription], what: str) -> list:
    from logscan.llm import Monitor

    t0 = time.perf_counter()
    verdicts = Monitor(backend, profile=domain).judge(list(descs))  # type: ignore[arg-type]
    print(
        f"llm {domain}: {len(descs)} distinct {what} in {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    return verdicts


def _judged(v: object) -> tuple[float, bool]:
    score, label = getattr(v, "score", None), getattr(v, "label", None)
    ok = score is not None and label in ("normal", "anomaly")
    return (float(score) if ok else np.nan, label == "anomaly")  # type: ignore[arg-type]


def llm_scores(
    backend_name: str, domain: str, evals: Sequence[LogData]
) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Per evaluated log, the embedded LLM's P(anomaly) per step (NaN where undescribed or
    undetermined) and its flag (label ``anomaly``, as fusion reads it), two ways:

    * ``llm``: the scene (every object of the step in one prompt), as the monitor asks;
    * ``llm:object``: each object alone (a one-object scene with the step's task
      context), the step's score the largest, flagged when any object is.

    Each distinct description (scene, or object with its context) is asked once; the
    shared prompt prefix stays cached, so an object costs only its own tokens."""
    from logscan.llm import make_backend

    backend = make_backend(backend_name, n_ctx=4096)

    def alone(d: SceneDescription, o: object) -> SceneDescription:
        return SceneDescription((o,), d.source, d.context)  # type: ignore[arg-type]

    scenes: dict[str, SceneDescription] = {}
    objects: dict[str, SceneDescription] = {}
    for x in evals:
        for d in x.descriptions:
            if d.observed:
                scenes.setdefault(d.digest(), d)
                for o in d.objects:
                    one = alone(d, o)
                    objects.setdefault(one.digest(), one)

    def judged(asked: dict[str, SceneDescription], what: str) -> dict[str, tuple[float, bool]]:
        verdicts = _judge(backend, domain, list(asked.values()), what)
        return {k: _judged(v) for k, v in zip(asked, verdicts, strict=True)}

    by_scene, by_object = judged(scenes, "scenes"), judged(objects, "objects")
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {"llm": {}, "llm:object": {}}
    for x in evals:
        sc, obj = [], []
        for d in x.descriptions:
            if not d.observed:
                sc.append((np.nan, False))
                obj.append((np.nan, False))
                continue
            sc.append(by_scene[d.digest()])
            got = [by_object[alone(d, o).digest()] for o in d.objects]
            finite = [g[0] for g in got if np.isfinite(g[0])]
            obj.append((max(finite) if finite else np.nan, any(g[1] for g in got)))
        for name, rows in (("llm", sc), ("llm:object", obj)):
            out[name][x.rel] = (
                np.array([r[0] for r in rows], dtype=np.float64),
                np.array([r[1] for r in rows], dtype=np.float64),
            )
    return out


FUSIONS = ("any", "2of", "fisher")


def nominal_p(det: object, s: np.ndarray) -> np.ndarray:
    """P-value of each score among the detector's held-out nominal scores (NaN -> 1)."""
    cal = np.sort(np.asarray(getattr(det, "calibration_scores_", np.zeros(0)), dtype=np.float64))
    ge = cal.size - np.searchsorted(cal, np.nan_to_num(s, nan=-np.inf), side="left")
    return (1.0 + ge) / (cal.size + 1.0)


def candidate_fusions(bundle: DetectorBundle, s: dict[str, np.ndarray]) -> None:
    """Add ``fuse:any`` / ``fuse:2of`` / ``fuse:fisher`` flags (and the Fisher statistic)."""
    from scipy.stats import chi2

    names = [n for n in bundle.detectors if n in s]
    if len(names) < 2:  # nothing to combine: the rows stay empty
        return
    flags = np.stack([bundle.flag(n, s[n]) for n in names])
    s["fuse:any"] = flags.any(axis=0).astype(np.float64)
    s["fuse:2of"] = (flags.sum(axis=0) >= 2).astype(np.float64)
    stat = -2.0 * sum(np.log(nominal_p(bundle.detectors[n], s[n])) for n in names)
    s["fuse:fisher#score"] = stat
    s["fuse:fisher"] = (stat > chi2.ppf(0.95, 2 * len(names))).astype(np.float64)


def evaluate_corpus(
    root: Path,
    describer: str = "relations",
    detectors: Sequence[str] = DETECTORS,
    llm: str | None = None,
) -> dict[str, object]:
    truth = json.loads((root / "groundtruth.json").read_text())["logs"]
    t0 = time.perf_counter()
    logs = []
    for p in find_logs(root):
        logs.append(read_log(p, root, describer))
        print(
            f"read {logs[-1].rel}: {len(logs[-1].t_ns)} frames ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
        )
    fit_set, eval_set = split_of(root, logs)
    report: dict[str, object] = {
        "corpus": str(root),
        "describer": describer,
        "read_s": round(time.perf_counter() - t0, 1),
        "frames": sum(len(x.t_ns) for x in logs),
    }
    for domain in ("driving", "manipulation"):
        nominal = [x for x in logs if x.domain == domain and x.rel in fit_set]
        evals = [x for x in logs if x.domain == domain and x.rel in eval_set]
        if not nominal or not evals:
            continue
        images = [im for x in nominal for im in x.images]
        descs = [d for x in nominal for d in x.descriptions if d.observed]
        groups = [x.rel for x in nominal for _ in x.t_ns]
        dgroups = [x.rel for x in nominal for d in x.descriptions if d.observed]
        t1 = time.perf_counter()
        dets = [d for d in detectors if domain in get_detector(d).profiles]
        bundle = fit_bundle(
            dets,
            images=images,
            descriptions=descs,
            seed=0,
            groups=dgroups,
            image_groups=groups,
        )
        fit_s = time.perf_counter() - t1
        print(f"{root} {domain}: fitted on {len(images)} frames in {fit_s:.0f} s", file=sys.stderr)
        scores: dict[str, dict[str, np.ndarray]] = {}
        for x in evals:
            s = bundle.score_images(x.images)
            observed = np.array([d.observed for d in x.descriptions], dtype=bool)
            for n, v in bundle.score_descriptions(x.descriptions).items():
                s[n] = np.where(observed, v, np.nan)
            s["fused"] = fused_flags(bundle, x, s, domain).astype(np.float64)
            candidate_fusions(bundle, s)
            scores[x.rel] = s
        names = [*dets, "fused"]
        names += [f"fuse:{f}" for f in FUSIONS if f"fuse:{f}" in scores[evals[0].rel]]
        if llm:
            for name, per_log in llm_scores(llm, domain, evals).items():
                for rel, (p_anomaly, flag) in per_log.items():
                    scores[rel][name] = p_anomaly
                    scores[rel][f"{name}#flag"] = flag
                names.append(name)
        report[domain] = {
            "n_nominal_frames": len(images),
            "n_eval_logs": len(evals),
            "fit_s": round(fit_s, 1),
            "thresholds": bundle.thresholds,
            "nominal_scores": {
                n: {
                    f"q{int(q * 100)}": round(float(np.quantile(cal, q)), 3)
                    for q in (0.5, 0.9, 0.95, 1.0)
                }
                for n, det in bundle.detectors.items()
                if (cal := getattr(det, "calibration_scores_", None)) is not None and len(cal)
            },
            "fused": [d for d in ScanConfigFused(domain) if d in bundle.detectors],
            "detectors": {
                n: {
                    **_metrics(domain, n, evals, scores, truth, bundle),
                    "AUROC": _auroc(domain, n, evals, scores, truth),
                }
                for n in names
            },
        }
    return report


def ScanConfigFused(domain: str) -> tuple[str, ...]:
    from logscan.config import ScanConfig

    return FUSED_OVERRIDE.get(domain) or ScanConfig().fused_for(domain)


def _auroc(
    domain: str,
    name: str,
    evals: Sequence[LogData],
    scores: dict[str, dict[str, np.ndarray]],
    truth: dict[str, dict[str, object]],
) -> float | None:
    if name == "fused" or name in ("fuse:any", "fuse:2of"):
        return None
    pos: list[np.ndarray] = []
    neg: list[np.ndarray] = []
    for x in evals:
        s = scores[x.rel].get(f"{name}#score", scores[x.rel][name])
        intervals = truth[x.rel]["anomaly_intervals"]
        inside = _in_intervals(x.t_ns, intervals) if intervals else np.zeros(len(s), bool)  # type: ignore[arg-type]
        if domain == "manipulation" and truth[x.rel]["scenario"] == "semantic_distractor":
            pos.append(s[inside])
            continue
        pos.append(s[inside])
        neg.append(s[~inside])
    return auroc(
        np.concatenate(pos) if pos else np.zeros(0), np.concatenate(neg) if neg else np.zeros(0)
    )


def _flags(name: str, bundle: DetectorBundle, s: dict[str, np.ndarray]) -> np.ndarray:
    if name == "fused" or name.startswith("fuse:"):
        return s[name] > 0.5
    if name.startswith("llm"):
        return s[f"{name}#flag"] > 0.5
    return bundle.flag(name, s[name])


def table(reports: Sequence[dict[str, object]]) -> str:
    """Every detector and the fused flag side by side, per corpus."""
    lines = []
    for rep in reports:
        lines.append(f"== {rep['corpus']}")
        drv = rep.get("driving") or {}
        man = rep.get("manipulation") or {}
        lines.append(
            f"{'detector':<12} {'drv TPR':>8} {'drv TNR':>8} {'drv AUROC':>10} "
            f"{'semantic':>9} {'neutral':>8} {'base FPR':>9} {'man AUROC':>10} "
            f"{'ctx TPR':>8} {'hn TNR':>7} {'ctx sem':>8} {'ctx neu':>8}"
        )
        for n in [*DETECTORS, "fused", *(f"fuse:{f}" for f in FUSIONS), "llm", "llm:object"]:
            if n not in (drv or {}).get("detectors", {}) and n not in (man or {}).get(
                "detectors", {}
            ):  # type: ignore[union-attr]
                continue
            d = drv.get("detectors", {}).get(n, {}) if drv else {}  # type: ignore[union-attr]
            m = man.get("detectors", {}).get(n, {}) if man else {}  # type: ignore[union-attr]

            def f(v: object) -> str:
                return "-" if v is None else f"{v:.2f}"

            lines.append(
                f"{n:<12} {f(d.get('TPR')):>8} {f(d.get('TNR')):>8} {f(d.get('AUROC')):>10} "
                f"{f(m.get('semantic_flagged')):>9} {f(m.get('neutral_flagged')):>8} "
                f"{f(m.get('baseline_step_fpr')):>9} {f(m.get('AUROC')):>10} "
                f"{f(d.get('ctx_TPR')):>8} {f(d.get('hn_TNR')):>7} "
                f"{f(m.get('ctx_semantic_flagged')):>8} {f(m.get('ctx_neutral_flagged')):>8}"
            )
    return "\n".join(lines)


def evaluate(samples: Path) -> dict[str, object]:
    """One corpus's report (kept for callers of the single-corpus form)."""
    return evaluate_corpus(samples)


def _family(rel: str) -> str:
    """``ctx`` for the contextual family's anomalous logs, ``hn`` for its hard negatives."""
    name = Path(rel).name
    return "ctx" if name.startswith("ctx_") else "hn" if name.startswith("hn_") else ""


def _metrics(
    domain: str,
    name: str,
    evals: Sequence[LogData],
    scores: dict[str, dict[str, np.ndarray]],
    truth: dict[str, dict[str, object]],
    bundle: DetectorBundle,
) -> dict[str, float]:
    if domain == "driving":
        tp = n_int = tn = n_out = ctx_tp = ctx_n = hn_tn = hn_n = 0
        for x in evals:
            flags = _flags(name, bundle, scores[x.rel])
            intervals = truth[x.rel]["anomaly_intervals"]  # type: ignore[index]
            contextual = _family(x.rel) == "ctx"
            for a, b in intervals:  # type: ignore[union-attr]
                n_int += 1
                hit = bool(flags[_in_intervals(x.t_ns, [(a, b)])].any())
                tp += hit
                ctx_n += contextual
                ctx_tp += hit and contextual
            outside = ~_in_intervals(x.t_ns, intervals)  # type: ignore[arg-type]
            n_out += int(outside.sum())
            tn += int((~flags[outside]).sum())
            if _family(x.rel) == "hn":
                hn_n += int(outside.sum())
                hn_tn += int((~flags[outside]).sum())
        return {
            "TPR": round(tp / max(1, n_int), 3),
            "TNR": round(tn / max(1, n_out), 3),
            "intervals": n_int,
            # the contextual family: its anomaly intervals, and its hard negatives' steps
            "ctx_TPR": round(ctx_tp / ctx_n, 3) if ctx_n else None,
            "ctx_intervals": ctx_n,
            "hn_TNR": round(hn_tn / hn_n, 3) if hn_n else None,
        }
    flagged: dict[str, list[bool]] = defaultdict(list)
    base_fp = base_n = 0
    for x in evals:
        scen = str(truth[x.rel]["scenario"])
        flags = _flags(name, bundle, scores[x.rel])
        if scen == "baseline":
            base_fp += int(flags.sum())
            base_n += len(flags)
            continue
        # Semantic distractors: flagged while in view (the ground-truth interval).
        # Neutral ones are no anomaly (empty intervals): any flag in the episode counts.
        intervals = truth[x.rel]["anomaly_intervals"]
        inside = _in_intervals(x.t_ns, intervals) if intervals else np.ones(len(flags), bool)  # type: ignore[arg-type]
        flagged[scen].append(bool(flags[inside].any()))
        if _family(x.rel) == "ctx":
            flagged[f"ctx:{scen}"].append(bool(flags[inside].any()))
    ctx_sem, ctx_neu = flagged.get("ctx:semantic_distractor"), flagged.get("ctx:neutral_distractor")
    return {
        "ctx_semantic_flagged": round(float(np.mean(ctx_sem)), 3) if ctx_sem else None,
        "ctx_neutral_flagged": round(float(np.mean(ctx_neu)), 3) if ctx_neu else None,
        "semantic_flagged": round(float(np.mean(flagged["semantic_distractor"])), 3),
        "neutral_flagged": round(float(np.mean(flagged["neutral_distractor"])), 3),
        "baseline_step_fpr": round(base_fp / max(1, base_n), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--corpus",
        type=Path,
        action="append",
        default=None,
        help="a corpus root (repeatable; default: sample_logs and eval_logs where present)",
    )
    ap.add_argument("--samples", type=Path, default=None, help="alias of one --corpus")
    ap.add_argument(
        "--fused",
        action="append",
        default=[],
        metavar="DOMAIN=DET,DET",
        help="fuse these detectors in a domain instead of the defaults (a fusion candidate)",
    )
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--describer",
        choices=("annotations", "relations"),
        default="relations",
        help="how descriptions are made (default relations, the scan's default)",
    )
    ap.add_argument(
        "--detectors", default=",".join(DETECTORS), help="comma-separated detectors to fit"
    )
    ap.add_argument(
        "--llm",
        choices=("local", "llamacpp"),
        default=None,
        help="also judge every evaluated step with the embedded LLM (its own row and AUROC)",
    )
    ap.add_argument(
        "--threads", type=int, default=None, help="torch threads (1 is fastest on a busy box)"
    )
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    roots = list(args.corpus or [])
    if args.samples:
        roots.append(args.samples)
    if not roots:
        roots = [p for p in (Path("sample_logs"), Path("eval_logs")) if p.is_dir()]
    dets = tuple(d for d in args.detectors.split(",") if d)
    for spec in args.fused:
        domain, _, names = spec.partition("=")
        FUSED_OVERRIDE[domain] = tuple(n for n in names.split(",") if n)
    reports = [evaluate_corpus(r, args.describer, dets, args.llm) for r in roots]
    text = json.dumps({"corpora": reports}, indent=2, sort_keys=True, default=float)
    print(text)
    print(table(reports))
    if args.json:
        atomic_write_text(args.json, text)


if __name__ == "__main__":
    main()
