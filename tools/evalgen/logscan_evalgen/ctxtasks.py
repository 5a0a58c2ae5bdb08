"""The contextual family's episodes: perception that logs class labels only, no colour.

A stack that says "block", "bowl" and "mug" but no colour leaves the task's colours to the
``/task`` instruction alone, so a distractor matters only by what its class resembles:
a mug or a teacup (open containers, like the bowl, in the bowl's colour: semantic) or a
stapler or scissors (like nothing on the table, in a colour no block or bowl has:
neutral). The development episodes use other nouns (cup, soup plate; hole punch,
calculator: none of them a distractor of the evaluated split).
"""

from __future__ import annotations

from typing import Literal

from logscan_evalgen.ctxdrives import EPISODE_SEEDS, EVAL_VERSION
from logscan_evalgen.tasks import Episode, Thing, as_neutral, imitated, with_instructions

#: Lookalike containers (each imitates the bowl in its colour) and neutral things.
LOOKALIKE = (
    Thing("mug", "a ceramic coffee mug, open at the top", "blue", "ring", "bowl"),
    Thing("teacup", "a porcelain teacup without its saucer", "green", "ring", "bowl"),
)
NEUTRAL_CTX = (
    Thing("stapler", "a desk stapler", "black", "bar"),
    Thing("scissors", "a pair of office scissors", "brown", "stick"),
)
DEV_LOOKALIKE = (
    Thing("cup", "a plastic drinking cup", "yellow", "ring", "bowl"),
    Thing("soup plate", "a deep soup plate", "white", "disc", "bowl"),
)
DEV_NEUTRAL_CTX = (
    Thing("hole punch", "a two-hole paper punch", "gray", "bar"),
    Thing("calculator", "a pocket calculator", "black", "bar"),
)


def _eps(
    split: Literal["fit", "eval", "dev"],
    seed: int,
    sem: tuple[Thing, ...],
    neu: tuple[Thing, ...],
    tasks: list[tuple[str, str, str, str]],
) -> list[Episode]:
    out: list[Episode] = []
    for i, thing in enumerate(sem):
        block, bowl = imitated(thing, *tasks[i][:2])
        out.append(
            Episode(
                f"{split}/manip/ctx_lookalike_{i + 1:02d}",
                split,
                "labels",
                seed + i,
                block,
                bowl,
                *tasks[i][2:],
                "semantic_distractor",
                thing,
                2.0 + 0.5 * i,
                6.5,
                labels_only=True,
                family="contextual",
            )
        )
    for i, thing in enumerate(neu):
        block, bowl, db, dw = tasks[2 + i]
        out.append(
            Episode(
                f"{split}/manip/ctx_neutral_{i + 1:02d}",
                split,
                "labels",
                seed + 2 + i,
                block,
                bowl,
                db,
                dw,
                "neutral_distractor",
                as_neutral(thing, block, bowl, db, dw),
                1.5 + 0.5 * i,
                7.0,
                labels_only=True,
                family="contextual",
            )
        )
    return out


def ctx_episodes() -> list[Episode]:
    """The clean label-only fitting episode and the 4 evaluated ones (2 semantic, 2 neutral)."""
    fit = Episode(
        "fit/manip/labels_only_01",
        "fit",
        "labels",
        520,
        "green",
        "blue",
        "red",
        "yellow",
        "baseline",
        labels_only=True,
        family="contextual",
    )
    tasks = [
        ("red", "", "yellow", "green"),
        ("purple", "", "orange", "white"),
        ("orange", "teal", "red", "yellow"),
        ("white", "blue", "green", "red"),
    ]
    # each version draws them afresh, as it does the drives (ctxdrives.EPISODE_SEEDS)
    evaluated = _eps("eval", EPISODE_SEEDS[EVAL_VERSION], LOOKALIKE, NEUTRAL_CTX, tasks)
    return with_instructions([fit, *evaluated], offset=2)


def ctx_dev_episodes() -> list[Episode]:
    """The 4 development episodes (other nouns, tasks and seeds)."""
    tasks = [
        ("teal", "", "purple", "gray"),
        ("brown", "", "red", "orange"),
        ("green", "orange", "blue", "purple"),
        ("yellow", "red", "teal", "white"),
    ]
    return with_instructions(_eps("dev", 1500, DEV_LOOKALIKE, DEV_NEUTRAL_CTX, tasks), offset=1)


__all__ = [
    "DEV_LOOKALIKE",
    "DEV_NEUTRAL_CTX",
    "LOOKALIKE",
    "NEUTRAL_CTX",
    "ctx_dev_episodes",
    "ctx_episodes",
]
