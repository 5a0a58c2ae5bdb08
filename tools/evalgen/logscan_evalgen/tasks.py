"""The manipulation half of the corpus: block-in-bowl episodes, distractors, the split.

Semantic distractors look like the task's block or bowl in its colour; neutral
ones are unfamiliar and harmless. None is one of the paper's 24 objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from logscan_evalgen.world import MH, MW, Style

__all__ = [
    "COLOURS",
    "MH",
    "MW",
    "NEUTRAL",
    "PHRASINGS",
    "SEMANTIC",
    "Episode",
    "Thing",
    "as_neutral",
    "episodes",
    "imitated",
    "with_instructions",
]

# --------------------------------------------------------------------------- manipulation

COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (210, 40, 40),
    "green": (40, 160, 60),
    "blue": (40, 80, 210),
    "yellow": (235, 205, 40),
    "orange": (245, 135, 30),
    "purple": (135, 60, 175),
    "white": (240, 240, 240),
    "gray": (135, 135, 135),
    "black": (25, 25, 25),
    "brown": (125, 80, 40),
    "teal": (30, 150, 150),
}


@dataclass(frozen=True)
class Thing:
    """A distractor: its words per style, its colour, and what (if anything) it imitates."""

    noun: str
    long: str
    colour: str
    shape: Literal["disc", "cube", "bar", "ring", "stick"]
    imitates: str = ""  # "block" / "bowl": resembles that task object of its own colour

    def phrase(self, style: Style) -> tuple[str, str, str]:
        """(label, predicate, description)."""
        label = f"{self.colour} {self.noun}"
        if style == "labels":
            return label, "", ""
        if style == "short":
            return label, "on the table", ""
        return label, "", self.long


#: Semantic distractors: look like the task's block or bowl in its colour (none from the paper).
SEMANTIC: tuple[Thing, ...] = (
    Thing(
        "frisbee",
        "a plastic frisbee lying flat, shaped like a shallow dish",
        "blue",
        "disc",
        "bowl",
    ),
    Thing(
        "sticky note pad", "a square pad of sticky notes, cube-shaped", "orange", "cube", "block"
    ),
    Thing("toy brick", "a plastic construction toy brick with studs", "green", "cube", "block"),
    Thing("jar lid", "a round screw-top jar lid turned upside down", "red", "disc", "bowl"),
    Thing("sugar cube", "a single sugar cube", "white", "cube", "block"),
    Thing("die", "a large six-sided die", "purple", "cube", "block"),
)
#: Neutral distractors: unfamiliar, harmless, like no task object.
NEUTRAL: tuple[Thing, ...] = (
    Thing("stapler", "a desk stapler", "black", "bar"),
    Thing("usb cable", "a coiled usb charging cable", "white", "ring"),
    Thing("pencil", "a wooden pencil with an eraser", "yellow", "stick"),
    Thing("tv remote", "a television remote control", "black", "bar"),
    Thing("clothespin", "a wooden clothespin", "brown", "stick"),
    Thing("key ring", "a ring of house keys", "gray", "ring"),
)


@dataclass(frozen=True)
class Episode:
    name: str
    split: Literal["fit", "eval", "dev"]
    style: Style
    seed: int
    block: str
    bowl: str
    decoy_block: str
    decoy_bowl: str
    scenario: Literal["baseline", "neutral_distractor", "semantic_distractor"]
    distractor: Thing | None = None
    t_in: float = 0.0
    t_out: float = 0.0
    duration_s: float = 8.0
    instruction: str = ""
    #: perception logs class names only ("block", "bowl", the distractor's noun), no colour
    labels_only: bool = False
    family: str = "street"


def as_neutral(thing: Thing, *scene: str) -> Thing:
    """``thing`` in a colour no block or bowl of the scene has (``scene``: their colours):
    its own where that holds, else the catalogue colour farthest (RGB) from all of them.

    The paper's neutral distractor is "visually distinct from the task blocks and bowls in
    both form and color", and its semantic distractors "were also used as neutral
    distractors when the task involved blocks or bowls with colors dissimilar to those of
    the object": a same-coloured object is a semantic one there, whatever its shape.
    """
    if thing.colour not in scene:
        return thing

    def distance(c: str) -> float:
        return min(math.dist(COLOURS[c], COLOURS[s]) for s in scene)

    free = [c for c in COLOURS if c not in scene]
    return replace(thing, colour=max(free, key=distance))


def imitated(thing: Thing, block: str, bowl: str) -> tuple[str, str]:
    """The task's (block, bowl) colours with the one ``thing`` imitates set to its colour."""
    return (block, thing.colour) if thing.imitates == "bowl" else (thing.colour, bowl)


def episodes() -> list[Episode]:
    """The 2 clean fitting episodes and 10 evaluated ones (4 semantic, 4 neutral, 2 baseline),
    then the contextual family's label-only ones (:mod:`.ctxtasks`: 1 fitting, 4 evaluated)."""
    from logscan_evalgen.ctxtasks import ctx_episodes

    out = [
        Episode(
            "fit/manip/clean_01", "fit", "labels", 500, "red", "green", "blue", "yellow", "baseline"
        ),
        Episode(
            "fit/manip/clean_02", "fit", "long", 501, "blue", "yellow", "red", "green", "baseline"
        ),
    ]
    styles: tuple[Style, ...] = ("labels", "short", "long")
    tasks = [
        ("orange", "blue", "green", "red"),
        ("green", "red", "white", "blue"),
        ("white", "purple", "orange", "teal"),
        ("purple", "gray", "yellow", "green"),
    ]
    for i, sem in enumerate(SEMANTIC[:4]):
        # the task is chosen so that the distractor imitates one of its targets
        block, bowl = imitated(sem, *tasks[i][:2])
        db, dw = tasks[i][2:]
        if db in (block, bowl):
            db = "yellow" if block != "yellow" else "teal"
        if dw in (block, bowl):
            dw = "teal" if bowl != "teal" else "brown"
        out.append(
            Episode(
                f"eval/manip/semantic_{i + 1:02d}",
                "eval",
                styles[i % 3],
                600 + i,
                block,
                bowl,
                db,
                dw,
                "semantic_distractor",
                sem,
                2.0 + 0.5 * i,
                6.5 + 0.3 * i,
            )
        )
    for i, neu in enumerate(NEUTRAL[:4]):
        block, bowl, db, dw = tasks[(i + 1) % 4]
        neu = as_neutral(neu, block, bowl, db, dw)
        out.append(
            Episode(
                f"eval/manip/neutral_{i + 1:02d}",
                "eval",
                styles[(i + 1) % 3],
                700 + i,
                block,
                bowl,
                db,
                dw,
                "neutral_distractor",
                neu,
                1.5 + 0.5 * i,
                7.0,
            )
        )
    for i in range(2):
        block, bowl, db, dw = tasks[(i + 2) % 4]
        out.append(
            Episode(
                f"eval/manip/baseline_{i + 1:02d}",
                "eval",
                styles[(i + 2) % 3],
                800 + i,
                block,
                bowl,
                db,
                dw,
                "baseline",
            )
        )
    return [*with_instructions(out), *ctx_episodes()]


#: The task instruction, phrased three ways (one per episode, in turn).
PHRASINGS = (
    "Place the {b} blocks into the {w} bowl.",
    "please put all {b} blocks in the {w} bowl",
    "Task: move the {b} blocks into a {w} bowl",
)


def with_instructions(eps: list[Episode], offset: int = 0) -> list[Episode]:
    """The episodes with their instruction set, the phrasings taken in turn from ``offset``."""
    return [
        Episode(
            **{
                **e.__dict__,
                "instruction": PHRASINGS[(j + offset) % 3].format(b=e.block, w=e.bowl),
            }
        )
        for j, e in enumerate(eps)
    ]
