"""Shape resemblance for manipulation perception that logs class labels only.

A stack that logs "block", "bowl" and "mug" says nothing of colour, so the embedding
detector's target score (a distractor in the target's colour) has nothing to compare. The
semantic risk is still there: a mug is an open container like the bowl the robot must
fill. This detector judges frames whose perception names no colour at all (no basic colour
term in any object's label or description: where a stack logs colours, an object without
one is judged by the embedding detector's target score instead), and scores, for each
unfamiliar object, how much more its class resembles a task target's class than the
other classes the nominal data holds:

    resemblance = sim("a mug", "a bowl") - max over other nominal classes c of sim("a mug", "a c")

(MiniLM cosine similarities; the classes are the nominal objects' labels with colour
words removed, and the task's target nouns). A neutral object (a stapler, scissors)
resembles no task class more than the others and scores about 0 or below; nominal frames
score 0 (their objects are the task's own), so the threshold is ``threshold_floor`` (the
wording noise) unless the held-out nominal frames say more. Objects whose label names a
target's class ("bowl", "red blocks") are the task's and never scored; familiar objects
(within ``novelty_gate`` of a nominal label) neither.

Limits: MiniLM's word similarity is not shape -- "bowling ball" resembles "bowl" by its
letters, and a block's look-alikes (a die, a sugar cube) barely separate from neutral
objects (docs/results.md gives the measured numbers).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from logscan.detectors.base import (
    DEFAULT_CALIBRATION_FRACTION,
    DEFAULT_QUANTILE,
)
from logscan.detectors.embedding_relevance import BASIC_COLOUR_TERMS, SAME_COLOUR, colour_known
from logscan.detectors.options import check_number
from logscan.detectors.text import (
    DISTANCE_DECIMALS,
    TARGET_KEYS,
    THRESHOLD_FLOOR,
    task_targets,
)
from logscan.detectors.text_detector import TextDetector
from logscan.errors import DetectorError
from logscan.records import Reason, SceneDescription

_COLOURS = frozenset((*BASIC_COLOUR_TERMS, *SAME_COLOUR))


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def class_of(label: str) -> str:
    """A label's class without colour words ("green bowls" -> "bowls")."""
    return " ".join(w for w in _words(label) if w not in _COLOURS)


def names_class(label: str, noun: str) -> bool:
    """Whether ``label`` names the class ``noun`` ("blocks", "red block" name "block")."""
    return re.search(rf"\b{re.escape(noun)}(?:e?s)?\b", label.lower()) is not None


def _phrase(cls: str) -> str:
    return f"a {cls}"


class ResemblanceDetector(TextDetector):
    """How much an unfamiliar, colourless object's class resembles a task target's class."""

    name: ClassVar[str] = "resemblance"
    profiles: ClassVar[tuple[str, ...]] = ("manipulation",)

    def __init__(
        self,
        *,
        novelty_gate: float = 0.1,
        threshold_floor: float = THRESHOLD_FLOOR,
        calibration: str = "cross",
        model_path: str | None = None,
        runtime: str = "auto",
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        self._init_calibration(quantile, calibration_fraction)
        self.novelty_gate = check_number(
            novelty_gate, "resemblance: novelty_gate", ("[", 0, 1, "]")
        )
        self.threshold_floor = check_number(
            threshold_floor, "resemblance: threshold_floor", ("[", 0, 1, ")")
        )
        if calibration not in ("holdout", "cross"):
            raise DetectorError(
                f"resemblance: calibration {calibration!r} is not 'holdout' or 'cross'"
            )
        self.calibration = calibration
        self._init_text(model_path, runtime)

    def _fit(self, descs: list[SceneDescription]) -> None:
        if not descs:
            raise DetectorError(f"detector {self.name!r}: no nominal descriptions to fit on")
        self.classes_ = sorted({c for d in descs for o in d.objects if (c := class_of(o.label))})
        self.labels_ = sorted({o.label.strip().lower() for d in descs for o in d.objects})

    def fit(self, X: Any, *, groups: Sequence[str] | None = None) -> ResemblanceDetector:
        """Calibrate on held-out nominal logs, refit on all; threshold >= ``threshold_floor``."""
        self._fit_held_out(self._check_input(X), groups, self.calibration == "cross")
        self.offset_ = max(self.calibrated_threshold_, self.threshold_floor)
        return self

    # -- scoring ----------------------------------------------------------------
    def candidates(self, desc: SceneDescription) -> list[dict[str, Any]]:
        """Each scored object of a frame, highest first: its index, class, the target class
        it resembles most, the most similar other class and the resemblance."""
        targets = task_targets(desc.context)
        if not targets or not desc.objects or any(colour_known(o) for o in desc.objects):
            return []  # a stack that logs colours: the embedding detector's target score
        nouns = sorted({t.rpartition(" ")[2] for t in targets} | set(TARGET_KEYS.values()))
        target_nouns = sorted({t.rpartition(" ")[2] for t in targets})
        todo = []
        for i, o in enumerate(desc.objects):
            cls = class_of(o.label)
            if not cls or colour_known(o) or any(names_class(o.label, n) for n in nouns):
                continue
            todo.append((i, cls))
        if not todo:
            return []
        enc = self.encoder()
        known = self.labels_
        if known:
            emb = enc.encode([c for _, c in todo]).astype(np.float64)
            near = 1.0 - (emb @ enc.encode(known).T.astype(np.float64)).max(axis=1)
            todo = [t for t, d in zip(todo, near, strict=True) if d > self.novelty_gate]
        if not todo:
            return []
        others_all = sorted(set(self.classes_) | set(target_nouns))
        obj = enc.encode([_phrase(c) for _, c in todo]).astype(np.float64)
        out: list[dict[str, Any]] = []
        for noun in target_nouns:
            others = [c for c in others_all if not names_class(c, noun)]
            sim_t = obj @ enc.encode([_phrase(noun)])[0].astype(np.float64)
            if others:
                sims_o = obj @ enc.encode([_phrase(c) for c in others]).T.astype(np.float64)
                best_o = sims_o.max(axis=1)
                which = sims_o.argmax(axis=1)
            else:
                best_o = np.zeros(len(todo))
                which = np.zeros(len(todo), dtype=np.int64)
            for k, (i, cls) in enumerate(todo):
                out.append(
                    {
                        "index": i,
                        "class": cls,
                        "target": noun,
                        "other": others[int(which[k])] if others else None,
                        "score": round(float(sim_t[k] - best_o[k]), DISTANCE_DECIMALS),
                    }
                )
        out.sort(key=lambda c: -float(c["score"]))
        return out

    def _score(self, descs: list[SceneDescription]) -> np.ndarray:
        out = np.zeros(len(descs), dtype=np.float64)
        for i, d in enumerate(descs):
            cands = self.candidates(d)
            out[i] = max(0.0, cands[0]["score"]) if cands else 0.0
        return out

    def explain(self, X: Any, indices: Sequence[int] | None = None) -> list[list[Reason]]:
        """The colourless unfamiliar objects that resemble a target class, in words."""
        self._check_fitted()
        descs = self._check_input(X)
        idx = range(len(descs)) if indices is None else [int(i) for i in indices]
        off = self.offset_
        result = []
        for i in idx:
            d = descs[i]
            cands = self.candidates(d)
            if not cands:
                result.append(
                    [
                        Reason(
                            self.name,
                            "no unfamiliar object without a colour besides the task's own: "
                            f"score 0, threshold {off:.3g}",
                            0.0,
                            off,
                        )
                    ]
                )
                continue
            over = [c for c in cands if c["score"] > off] or cands[:1]
            reasons = []
            for c in over[:3]:
                other = f' than like "{c["other"]}"' if c["other"] else ""
                reasons.append(
                    Reason(
                        self.name,
                        f'"{c["class"]}" (no colour logged) resembles the task\'s "{c["target"]}" '
                        f"by {c['score']:.3g} more{other}, threshold {off:.3g}",
                        max(0.0, float(c["score"])),
                        off,
                        phrase=c["class"],
                        nearest=c["other"],
                        target=c["target"],
                        box=d.objects[c["index"]].box,
                    )
                )
            result.append(reasons)
        return result

    def _extra_meta(self) -> dict[str, Any]:
        return {"classes": self.classes_, "labels": self.labels_}

    def _set_extra_meta(self, meta: Mapping[str, Any]) -> None:
        self.classes_ = list(meta["classes"])
        self.labels_ = list(meta["labels"])


__all__ = ["ResemblanceDetector", "class_of", "colour_known", "names_class"]
