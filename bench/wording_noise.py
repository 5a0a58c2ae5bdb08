"""How far MiniLM puts two wordings of the same thing: the embedding threshold's floor.

Builds phrase pairs that differ only in wording ("car near the bench" / "car by the
bench", "truck" / "the truck", ...) from random pairs of the classes of the shipped
background vocabulary (``logscan/detectors/vocabulary/background.toml``: public
datasets' class lists, none of logscan's test corpora) and prints the cosine distances
per rewording and over all pairs. ``THRESHOLD_FLOOR`` in
``logscan/detectors/embedding.py`` is the 90th percentile printed here (0.085 with
the shipped MiniLM, seed 0, 60 pairs per rewording).

    python bench/wording_noise.py [--pairs 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path

import numpy as np
import tomllib

from logscan.detectors.embedding import THRESHOLD_FLOOR
from logscan.detectors.text import shared_encoder

VOCABULARY = Path(__file__).resolve().parents[1] / "logscan/detectors/vocabulary/background.toml"
REWORDINGS = (
    ("{a} near the {b}", "{a} by the {b}"),
    ("{a} on the {b}", "{a}, on the {b}"),
    ("{a} next to the {b}", "{a} beside the {b}"),
    ("{a}", "the {a}"),
    ("{a} on the road", "{a} on the street"),
    ("{a} left of the road", "{a} on the left of the road"),
    ("{a} behind the {b}", "{a} in back of the {b}"),
    ("{a} in front of the {b}", "{a}, in front of the {b}"),
)


def classes() -> list[str]:
    voc = tomllib.loads(VOCABULARY.read_text())["driving"]
    names = {
        c.replace("_", " ")
        for group in voc.values()
        for key, values in group.items()
        if key != "placements"
        for c in values
    }
    return sorted(names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=60, help="class pairs per rewording")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    names = classes()
    rnd = random.Random(args.seed)
    enc = shared_encoder()
    everything: list[float] = []
    print(f"{len(names)} background classes, {args.pairs} pairs per rewording")
    for x, y in REWORDINGS:
        dist = []
        for _ in range(args.pairs):
            a, b = rnd.sample(names, 2)
            e = enc.encode([x.format(a=a, b=b), y.format(a=a, b=b)]).astype(np.float64)
            e /= np.linalg.norm(e, axis=1, keepdims=True)
            dist.append(1.0 - float(e[0] @ e[1]))
        everything += dist
        print(f"  {x:26s} / {y:30s} median {np.median(dist):.3f}  q90 {np.quantile(dist, 0.9):.3f}")
    q = np.quantile(everything, [0.5, 0.75, 0.9, 0.95])
    print(
        f"all {len(everything)} pairs: median {q[0]:.3f}  q75 {q[1]:.3f}  q90 {q[2]:.3f}  "
        f"q95 {q[3]:.3f}; THRESHOLD_FLOOR = {THRESHOLD_FLOOR}"
    )


if __name__ == "__main__":
    main()
