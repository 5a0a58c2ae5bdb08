"""Contextual anomalies: familiar things in a combination nominal data never shows.

Every object is judged by what it is -- its label with its logged predicate and
description, the relations stage's geometry left out ("police officer signalling stop",
"green traffic light") -- embedded with the same offline MiniLM as the embedding
detector. Only familiar things are combined (each within ``familiar`` of a nominal
thing): a new thing is the embedding detector's to judge. Two kinds of combination:

* **pairs** of things that control traffic, in one frame: a traffic-control gesture and
  a signal state, two signs. A thing takes part when its label's MiniLM similarity to a
  ``reactive`` class (traffic lights and signs, traffic police) is at least
  ``reactive_gate``, and it is nearer that class than every ``passive`` one (road
  furniture that assigns no right of way: MiniLM puts "traffic cone" 0.66 near "traffic
  light") -- lists of classes, never of pairs. The pair's distance to the
  nominal pairs is the least, over the pairs of things that appeared together in a
  nominal frame, of the larger of the two things' distances, so a near pair counts as
  seen ("red traffic light" with an officer signalling stop, in other words); the score
  is how much farther that is than the farther thing alone is from anything nominal;
* **states**: a thing and the state the relations stage gave it -- its motion (``moving``,
  ``static``, ``carried``) and its place (``ego lane``, ``right of the road``...): the
  distance to the nominal things seen in that state, minus the distance to any nominal
  thing with a state. A traffic cone moving along the kerb (nominal cones stand still or
  ride on a truck; the things that move there are people), a "pedestrian" standing still
  in the ego lane (nominal people there cross it). A state counts once it has been held
  for ``persist_s`` seconds, in nominal data and in a scored frame alike: a crossing
  person the box noise calls static for one frame pair has not stood in the lane.

The frame's score is the largest combination score, thresholded like every detector at
the ``quantile`` of held-out nominal frames (each nominal log in turn, ``calibration =
"cross"``), and at least ``threshold_floor`` (MiniLM's wording noise). :meth:`explain`
names the combination, the nearest nominal one and the distances.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from logscan.detectors.base import (
    DEFAULT_CALIBRATION_FRACTION,
    DEFAULT_QUANTILE,
)
from logscan.detectors.embedding_relevance import DRIVING_REACTIVE
from logscan.detectors.options import check_number
from logscan.detectors.text import (
    DISTANCE_DECIMALS,
    THRESHOLD_FLOOR,
)
from logscan.detectors.text_detector import TextDetector
from logscan.detectors.things import (
    DEFAULT_PERSIST_S,
    fit_states,
    head_phrase,
    state_of,
    what_text,
)
from logscan.errors import DetectorError
from logscan.records import Reason, SceneDescription

#: What controls traffic: the embedding detector's reactive classes and traffic police.
CONTEXT_REACTIVE = (*DRIVING_REACTIVE, "police officer directing traffic")
#: What reads like traffic control but tells no one when to go: a thing nearer one of
#: these than to every reactive class takes part in no pair.
CONTEXT_PASSIVE = ("traffic cone", "construction barrier", "bollard")
#: At most this many combinations are named per frame (the highest first).
MAX_REASONS = 3


class CombinationDetector(TextDetector):
    """Pairs of familiar traffic controls never seen together (``combination``), or familiar
    things in a state never seen for them (``state``: :class:`StateDetector`)."""

    name: ClassVar[str] = "combination"
    #: A table top's combinations are its task (which colours meet is what the task says);
    #: its contextual risk, a look-alike of a target, is the embedding and resemblance
    #: detectors' work.
    profiles: ClassVar[tuple[str, ...]] = ("driving",)

    def __init__(
        self,
        *,
        pairs: bool = True,
        states: bool = False,
        persist_s: float = DEFAULT_PERSIST_S,
        familiar: float = 0.2,
        reactive_gate: float = 0.5,
        reactive: Sequence[str] = CONTEXT_REACTIVE,
        passive: Sequence[str] = CONTEXT_PASSIVE,
        calibration: str = "cross",
        threshold_floor: float = THRESHOLD_FLOOR,
        model_path: str | None = None,
        runtime: str = "auto",
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        self._init_calibration(quantile, calibration_fraction)
        for key, value in (("pairs", pairs), ("states", states)):
            if not isinstance(value, bool):
                raise DetectorError(f"{self.name}: {key} must be true or false, got {value!r}")
        if not (pairs or states):
            raise DetectorError(f"{self.name}: pairs and states are both off: nothing to score")
        if calibration not in ("holdout", "cross"):
            raise DetectorError(
                f"{self.name}: calibration {calibration!r} is not 'holdout' or 'cross'"
            )
        self.pairs = pairs
        self.states = states
        self.persist_s = check_number(persist_s, f"{self.name}: persist_s", ("[", 0, 60, "]"))
        self.familiar = check_number(familiar, f"{self.name}: familiar", ("(", 0, 1, "]"))
        self.reactive_gate = check_number(
            reactive_gate, f"{self.name}: reactive_gate", ("[", 0, 1, "]")
        )
        self.reactive = self._names(reactive, "reactive", "class names")
        self.passive = self._names(passive, "passive", "class names")
        self.calibration = calibration
        self.threshold_floor = check_number(
            threshold_floor, f"{self.name}: threshold_floor", ("[", 0, 1, ")")
        )
        self._init_text(model_path, runtime)

    # -- fitting --------------------------------------------------------------
    def _fit(self, descs: list[SceneDescription]) -> None:
        """The nominal things, the pairs seen together, and the things seen in each state."""
        if not descs:
            raise DetectorError(f"detector {self.name!r}: no nominal descriptions to fit on")
        whats = sorted({what_text(o) for d in descs for o in d.objects})
        index = {w: i for i, w in enumerate(whats)}
        pairs: set[tuple[int, int]] = set()
        states: dict[str, set[str]] = {}
        for d in descs:
            ids = sorted({index[what_text(o)] for o in d.objects})
            pairs.update((a, b) for k, a in enumerate(ids) for b in ids[k + 1 :])
            for o in d.objects:
                for st in fit_states(o, self.persist_s):
                    states.setdefault(st, set()).add(head_phrase(o.label))
        heads = sorted(set().union(*states.values())) if states else []
        head_index = {h: i for i, h in enumerate(heads)}
        self.what_texts_ = whats
        self.what_bank_ = self.encoder().encode(whats)  # (0, 384) for none
        self.head_texts_ = heads
        self.head_bank_ = self.encoder().encode(heads)
        self.pairs_ = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        self.state_names_ = sorted(states)
        self.state_members_ = [
            np.array(sorted(head_index[h] for h in states[k]), dtype=np.int64)
            for k in self.state_names_
        ]

    def fit(self, X: Any, *, groups: Sequence[str] | None = None) -> CombinationDetector:
        """Calibrate on held-out nominal logs (each in turn with ``calibration="cross"``),
        then refit on all of ``X``; the threshold is at least ``threshold_floor``."""
        self._fit_held_out(self._check_input(X), groups, self.calibration == "cross")
        self.offset_ = max(self.calibrated_threshold_, self.threshold_floor)
        return self

    # -- scoring ----------------------------------------------------------------
    def reactivity(self, texts: Sequence[str]) -> np.ndarray:
        """How much each thing controls traffic: its largest MiniLM similarity to a
        ``reactive`` class, in [0, 1] (a traffic light ~0.8, an officer signalling ~0.6,
        a tree ~0.35); 0 where a ``passive`` class is at least as near (a traffic cone)."""
        if not texts or not self.reactive:
            return np.ones(len(texts), dtype=np.float64)
        enc = self.encoder()
        emb = enc.encode(list(texts)).astype(np.float64)
        react = (emb @ enc.encode(self.reactive).T.astype(np.float64)).max(axis=1)
        if self.passive:
            near = (emb @ enc.encode(self.passive).T.astype(np.float64)).max(axis=1)
            react = np.where(near >= react, 0.0, react)
        return np.round(np.clip(react, 0.0, 1.0), DISTANCE_DECIMALS)

    def _distances(self, texts: Sequence[str], bank: np.ndarray | None = None) -> np.ndarray:
        """Cosine distances of ``texts`` to every nominal thing (rows: texts), or to the
        rows of ``bank``."""
        bank = self.what_bank_ if bank is None else bank
        if not texts or bank.shape[0] == 0:
            return np.ones((len(texts), bank.shape[0]), dtype=np.float64)
        emb = self.encoder().encode(list(texts)).astype(np.float64)
        dist = 1.0 - np.clip(emb @ bank.T.astype(np.float64), -1.0, 1.0)
        return np.round(dist, DISTANCE_DECIMALS)

    def combinations(self, desc: SceneDescription) -> list[dict[str, Any]]:
        """Every scored combination of a frame, highest first: ``score``, ``kind`` ("pair"
        or "state"), the objects' indices and texts, and the nearest nominal combination."""
        objs = desc.objects
        if not objs or self.what_bank_.shape[0] == 0:
            return []
        texts = [what_text(o) for o in objs]
        heads = [head_phrase(o.label) for o in objs]  # what kind of thing each is
        uniq = list(dict.fromkeys(texts))
        dist_u = self._distances(uniq)
        row = {t: dist_u[i] for i, t in enumerate(uniq)}
        alone = {t: float(row[t].min()) for t in uniq}
        out: list[dict[str, Any]] = []
        if self.pairs and self.pairs_.shape[0]:
            # what a thing is decides whether it controls traffic, not where it stands
            # ("lamp post by the road" reads like "sign by the road"), even where the
            # stack writes the place into its class names
            kind = dict(zip(texts, heads, strict=True))
            react = dict(zip(uniq, self.reactivity([kind[t] for t in uniq]), strict=True))
            controls = [
                t for t in uniq if react[t] >= self.reactive_gate and alone[t] <= self.familiar
            ]
            first, second = self.pairs_[:, 0], self.pairs_[:, 1]
            for k, ta in enumerate(controls):
                for tb in controls[k + 1 :]:
                    if kind[ta].lower() == kind[tb].lower():
                        # one kind twice, however worded ("traffic cone ahead in the lane"
                        # on a truck, "traffic cone by the road")
                        continue
                    ta_, tb_ = sorted((ta, tb))
                    da, db = row[ta_], row[tb_]
                    fwd = np.maximum(da[first], db[second])
                    rev = np.maximum(da[second], db[first])
                    k_f, k_r = int(fwd.argmin()), int(rev.argmin())
                    if fwd[k_f] <= rev[k_r]:
                        dist, near = float(fwd[k_f]), (int(first[k_f]), int(second[k_f]))
                    else:
                        dist, near = float(rev[k_r]), (int(second[k_r]), int(first[k_r]))
                    base = max(alone[ta_], alone[tb_])
                    out.append(
                        {
                            "kind": "pair",
                            "score": round(max(0.0, dist - base), DISTANCE_DECIMALS),
                            "objects": (texts.index(ta_), texts.index(tb_)),
                            "texts": (ta_, tb_),
                            "distance": dist,
                            "alone": base,
                            "nearest": (self.what_texts_[near[0]], self.what_texts_[near[1]]),
                        }
                    )
        if self.states and self.state_names_ and self.head_bank_.shape[0]:
            code = {n: i for i, n in enumerate(self.state_names_)}
            uniq_h = list(dict.fromkeys(heads))
            dist_h = self._distances(uniq_h, self.head_bank_)
            row_h = {h: dist_h[i] for i, h in enumerate(uniq_h)}
            for i, o in enumerate(objs):
                st = state_of(o, self.persist_s)
                if st is None:
                    continue
                d = row_h[heads[i]]
                base = float(d.min())
                if base > self.familiar:
                    continue  # no nominal thing of its kind has a state: a new thing
                near_state: str | None = None
                dist_state = 1.0
                if st in code:
                    members = self.state_members_[code[st]]
                    j = int(d[members].argmin())
                    dist_state, near_state = float(d[members][j]), self.head_texts_[int(members[j])]
                out.append(
                    {
                        "kind": "state",
                        "score": round(max(0.0, dist_state - base), DISTANCE_DECIMALS),
                        "objects": (i,),
                        "texts": (heads[i],),
                        "what": texts[i],
                        "state": st,
                        "distance": dist_state,
                        "alone": base,
                        "nearest": (near_state,),
                        "nearest_any": self.head_texts_[int(d.argmin())],
                    }
                )
        out.sort(key=lambda c: -float(c["score"]))
        return out

    def _score(self, descs: list[SceneDescription]) -> np.ndarray:
        out = np.zeros(len(descs), dtype=np.float64)
        for i, d in enumerate(descs):
            combos = self.combinations(d)
            out[i] = combos[0]["score"] if combos else 0.0
        return out

    # -- reasons ----------------------------------------------------------------
    def explain(self, X: Any, indices: Sequence[int] | None = None) -> list[list[Reason]]:
        """The combinations above the threshold (else the highest), in a reviewer's words."""
        self._check_fitted()
        descs = self._check_input(X)
        idx = range(len(descs)) if indices is None else [int(i) for i in indices]
        result: list[list[Reason]] = []
        for i in idx:
            d = descs[i]
            combos = self.combinations(d)
            if not combos:
                what = "no objects" if not d.objects else "no familiar combination to judge"
                result.append(
                    [
                        Reason(
                            self.name,
                            f"{what}: score 0, threshold {self.offset_:.3g}",
                            0.0,
                            self.offset_,
                        )
                    ]
                )
                continue
            over = [c for c in combos if c["score"] > self.offset_] or combos[:1]
            result.append([self._reason(d, c) for c in over[:MAX_REASONS]])
        return result

    def _reason(self, desc: SceneDescription, c: Mapping[str, Any]) -> Reason:
        off = self.offset_
        if c["kind"] == "pair":
            a, b = c["texts"]
            na, nb = c["nearest"]
            seen = (
                "a nominal frame has this pair or one near it"
                if c["score"] <= 0
                else "no nominal frame has this pair"
            )
            text = (
                f'"{a}" together with "{b}": {seen} (nearest: "{na}" with "{nb}", '
                f"{c['distance']:.3g} away; each alone is within {c['alone']:.3g} of a nominal "
                f"thing), score {c['score']:.3g}, threshold {off:.3g}"
            )
            phrase, nearest = f"{a} + {b}", f"{na} + {nb}"
        else:
            (a,) = c["texts"]
            (near,) = c["nearest"]
            seen = (
                f'nearest nominal thing in this state: "{near}", {c["distance"]:.3g} away'
                if near is not None
                else "no nominal thing is ever in this state"
            )
            what = f' ("{c["what"]}")' if c.get("what") and c["what"] != a else ""
            text = (
                f'"{a}"{what} {c["state"]}: {seen} (nearest nominal thing in any state: '
                f'"{c["nearest_any"]}", {c["alone"]:.3g}), score {c["score"]:.3g}, '
                f"threshold {off:.3g}"
            )
            phrase, nearest = f"{a}, {c['state']}", near
        box = desc.objects[c["objects"][0]].box
        return Reason(
            self.name, text, float(c["score"]), off, phrase=phrase, nearest=nearest, box=box
        )

    # -- persistence --------------------------------------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "what_bank": self.what_bank_,
            "head_bank": self.head_bank_,
            "pairs": self.pairs_,
        }
        for k, members in enumerate(self.state_members_):
            arrays[f"state_{k}"] = members
        return arrays

    def _set_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.what_bank_ = arrays["what_bank"]
        self.head_bank_ = arrays["head_bank"]
        self.pairs_ = arrays["pairs"].reshape(-1, 2)
        n_states = sum(1 for k in arrays if k.startswith("state_"))
        self.state_members_ = [arrays[f"state_{k}"] for k in range(n_states)]

    def _extra_meta(self) -> dict[str, Any]:
        return {"whats": self.what_texts_, "heads": self.head_texts_, "states": self.state_names_}

    def _set_extra_meta(self, meta: Mapping[str, Any]) -> None:
        self.what_texts_ = list(meta["whats"])
        self.head_texts_ = list(meta["heads"])
        self.state_names_ = list(meta["states"])


class StateDetector(CombinationDetector):
    """Familiar things in a state -- motion and place -- nominal data never shows them in.

    The same model as :class:`CombinationDetector` with the states scored instead of the
    pairs, so each has its own threshold (their scores are distances alike, but their
    nominal tails differ) and its own flag to fuse or not."""

    name: ClassVar[str] = "state"

    def __init__(
        self,
        *,
        pairs: bool = False,
        states: bool = True,
        persist_s: float = DEFAULT_PERSIST_S,
        familiar: float = 0.2,
        reactive_gate: float = 0.5,
        reactive: Sequence[str] = CONTEXT_REACTIVE,
        passive: Sequence[str] = CONTEXT_PASSIVE,
        calibration: str = "cross",
        threshold_floor: float = THRESHOLD_FLOOR,
        model_path: str | None = None,
        runtime: str = "auto",
        quantile: float = DEFAULT_QUANTILE,
        calibration_fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ) -> None:
        super().__init__(
            pairs=pairs,
            states=states,
            persist_s=persist_s,
            familiar=familiar,
            reactive_gate=reactive_gate,
            reactive=reactive,
            passive=passive,
            calibration=calibration,
            threshold_floor=threshold_floor,
            model_path=model_path,
            runtime=runtime,
            quantile=quantile,
            calibration_fraction=calibration_fraction,
        )


__all__ = [
    "CONTEXT_PASSIVE",
    "CONTEXT_REACTIVE",
    "CombinationDetector",
    "StateDetector",
    "fit_states",
    "head_phrase",
    "state_of",
    "what_text",
]
