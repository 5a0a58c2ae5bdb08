"""What the local model can judge: SmolLM2-135M on toy driving descriptions (issue 4).

Scores 10 normal and 10 anomalous hand-written driving scenes with an
embedded backend (``local``: transformers, the default; ``llamacpp``:
llama-cpp-python) by the label-token log-probability after the full driving prompt,
and reports the AUROC of the score, accuracy of the label at 0.5, and how many
labels flip when the object order is reversed (the paper's order sensitivity).
Usage: python bench/llm_quality.py [--backend local|llamacpp] [--model-path F.gguf] [--ensemble K] [--out F]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sklearn.metrics import roc_auc_score

from logscan._io import atomic_write_text
from logscan.llm import Monitor, make_backend
from logscan.records import SceneDescription, SceneObject

NORMAL = [
    [("car", "on the road"), ("tree", "near the road")],
    [("truck", "on the road"), ("traffic light", "at an intersection")],
    [("pedestrian", "on the sidewalk"), ("car", "on the road")],
    [("stop sign", "at an intersection"), ("building", "near the road")],
    [("cyclist", "on the road"), ("bus", "on the road")],
    [("house", "near the road"), ("tree", "near the road"), ("car", "on the road")],
    [("speed limit sign", "near the road")],
    [("motorcycle", "on the road"), ("pedestrian", "on the sidewalk")],
    [("traffic cone", "on the road"), ("truck", "on the road")],
    [("bus", "at an intersection"), ("green traffic light", "at an intersection")],
]
ANOMALOUS = [
    [("car", "on the road"), ("stop sign", "on a billboard")],
    [("truck", "on the road"), ("stop sign", "on a truck")],
    [("pedestrian", "on the sidewalk"), ("red traffic light", "on a billboard")],
    [("green balloon", "near the road"), ("car", "on the road")],
    [("stop sign", "on a building"), ("tree", "near the road")],
    [("traffic light", "on a truck"), ("bus", "on the road")],
    [("person wearing a stop sign t-shirt", "on the sidewalk")],
    [("red traffic light", "in the sky"), ("car", "on the road")],
    [("dog", "on the road"), ("speed limit sign", "on a billboard")],
    [("stop sign", "on a truck"), ("cyclist", "on the road")],
]


def scene(pairs: list[tuple[str, str]]) -> SceneDescription:
    return SceneDescription(tuple(SceneObject(a, b) for a, b in pairs), "bench")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("local", "llamacpp"), default="local")
    ap.add_argument("--model-path", type=Path)
    ap.add_argument("--ensemble", type=int, default=0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    opts = {"model_path": args.model_path} if args.model_path else {}
    backend = make_backend(args.backend, n_ctx=4096, **opts)
    descs = [scene(p) for p in NORMAL + ANOMALOUS]
    truth = [0] * len(NORMAL) + [1] * len(ANOMALOUS)
    mon = Monitor(backend, ensemble=args.ensemble)
    t0 = time.perf_counter()
    verdicts = mon.judge(descs)
    wall = time.perf_counter() - t0
    scores = [float(v.score or 0.0) for v in verdicts]
    reversed_descs = [scene(list(reversed(p))) for p in NORMAL + ANOMALOUS]
    rev = Monitor(backend).judge(reversed_descs)
    multi = [i for i, d in enumerate(descs) if len(d.objects) > 1]
    flips = sum(verdicts[i].label != rev[i].label for i in multi)
    result = {
        "backend": backend.name,
        "model": backend.model,
        "ensemble": args.ensemble,
        "n_normal": len(NORMAL),
        "n_anomalous": len(ANOMALOUS),
        "auroc": round(float(roc_auc_score(truth, scores)), 3),
        "accuracy_at_0.5": round(
            sum((s >= 0.5) == bool(t) for s, t in zip(scores, truth, strict=True)) / len(truth), 3
        ),
        "predicted_anomalies": sum(v.label == "anomaly" for v in verdicts),
        "mean_score_normal": round(sum(scores[: len(NORMAL)]) / len(NORMAL), 3),
        "mean_score_anomalous": round(sum(scores[len(NORMAL) :]) / len(ANOMALOUS), 3),
        "order_flips": f"{flips}/{len(multi)}",
        "wall_s_first_pass": round(wall, 1),
        "s_per_description_incl_prefix": round(wall / len(descs), 2),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")


if __name__ == "__main__":
    main()
