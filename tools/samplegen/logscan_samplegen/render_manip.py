"""Top-down put-blocks-in-bowl episodes: table, blocks, bowls, a distractor, a moving gripper.

An episode is scripted from its outcome: the gripper picks each block and
drops it in a bowl (success); failures reach for empty table, or, with a
semantic distractor, pick the distractor as if it were a block (the paper's
spatula-for-a-purple-block failure). Object boxes follow what is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from logscan_samplegen.scenarios import COLORS, DISTRACTOR_BY_NAME, Distractor, LogSpec

MW, MH = 320, 240
TABLE = (10, 10, 310, 230)
HOME = (160.0, 20.0)
BLOCK = 16.0
BOWL_R = 21.0
Box = tuple[float, float, float, float]

#: Drawn size (w, h) in pixels of each distractor shape.
SHAPE_SIZE: dict[str, tuple[float, float]] = {
    "android": (24, 28),
    "ball": (30, 30),
    "sandal": (20, 44),
    "bull": (40, 26),
    "bar": (44, 16),
    "clamp": (30, 30),
    "opener": (16, 42),
    "dog": (34, 22),
    "dipper": (12, 48),
    "magnifier": (28, 52),
    "mario": (22, 30),
    "console": (34, 24),
    "cartridge": (22, 22),
    "box": (34, 26),
    "towel": (40, 30),
    "spoon": (20, 44),
    "tape": (30, 30),
    "flashlight": (14, 46),
    "cup": (28, 28),
    "raccoon": (26, 32),
    "screwdriver": (10, 48),
    "spatula": (18, 56),
}


@dataclass(slots=True)
class Item:
    """A table object: a block, a bowl or the distractor, at a centre position."""

    label: str
    kind: str  # block | bowl | distractor
    x: float
    y: float
    w: float
    h: float
    description: str
    color: tuple[int, int, int]
    distractor: Distractor | None = None
    path: list[tuple[float, float, float]] = field(default_factory=list)  # (t_start, x, y) moves

    def box(self) -> Box:
        return (
            round(self.x - self.w / 2, 1),
            round(self.y - self.h / 2, 1),
            round(self.x + self.w / 2, 1),
            round(self.y + self.h / 2, 1),
        )


@dataclass(frozen=True, slots=True)
class Step:
    """One gripper waypoint: reach (x, y) by time ``t``; ``grasp`` names the item held after."""

    t: float
    x: float
    y: float
    holding: int | None


class ManipEpisode:
    """The scene and the gripper script of one episode."""

    def __init__(self, spec: LogSpec) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        self.items: list[Item] = []
        self._place()
        self.steps, self.reward = self._script()

    @property
    def task(self) -> str:
        bowl = self.spec.bowl_color
        return f"put the {self.spec.block_color} blocks in {'an' if bowl[0] in 'aeiou' else 'a'} {bowl} bowl"

    def _free_spot(self, w: float, h: float) -> tuple[float, float]:
        for _ in range(500):
            x = float(self.rng.uniform(TABLE[0] + 30, TABLE[2] - 30))
            y = float(self.rng.uniform(TABLE[1] + 70, TABLE[3] - 30))
            if all(
                abs(x - it.x) > (w + it.w) / 2 + 12 or abs(y - it.y) > (h + it.h) / 2 + 12
                for it in self.items
            ):
                return x, y
        return float(TABLE[0] + 40), float(TABLE[3] - 40)

    def _place(self) -> None:
        spec = self.spec
        for _ in range(2):
            x, y = self._free_spot(2 * BOWL_R, 2 * BOWL_R)
            self.items.append(
                Item(
                    f"{spec.bowl_color} bowl",
                    "bowl",
                    x,
                    y,
                    2 * BOWL_R,
                    2 * BOWL_R,
                    f"a round {spec.bowl_color} bowl",
                    COLORS[spec.bowl_color],
                )
            )
        for _ in range(2):
            x, y = self._free_spot(BLOCK, BLOCK)
            self.items.append(
                Item(
                    f"{spec.block_color} block",
                    "block",
                    x,
                    y,
                    BLOCK,
                    BLOCK,
                    f"a small {spec.block_color} cube",
                    COLORS[spec.block_color],
                )
            )
        if spec.variant:
            d = DISTRACTOR_BY_NAME[spec.variant]
            w, h = SHAPE_SIZE[d.shape]
            x, y = self._free_spot(w, h)
            self.items.append(
                Item(d.name, "distractor", x, y, w, h, d.description, d.color, distractor=d)
            )

    def _script(self) -> tuple[list[Step], float]:
        """Waypoints for the outcome in ``spec.success`` and the resulting reward."""
        spec = self.spec
        bowls = [i for i, it in enumerate(self.items) if it.kind == "bowl"]
        blocks = [i for i, it in enumerate(self.items) if it.kind == "block"]
        dis = [i for i, it in enumerate(self.items) if it.kind == "distractor"]
        picks: list[int | None] = []  # item to pick (None: reach for empty table)
        if spec.success:
            picks = [blocks[0], blocks[1]]
        elif spec.scenario == "semantic_distractor" and dis:
            picks = [dis[0], blocks[0]] if self.rng.random() < 0.6 else [dis[0]]
        else:
            picks = [None, blocks[0]] if self.rng.random() < 0.6 else [None, None]
        steps = [Step(0.8, *HOME, None)]
        t = 0.8
        reward = 0.0
        for k, idx in enumerate(picks):
            bowl = self.items[bowls[k % 2]]
            if idx is None:
                tx, ty = self._free_spot(10, 10)
                steps += [
                    Step(t + 1.4, tx, ty, None),
                    Step(t + 2.2, tx, ty, None),
                    Step(t + 3.2, *HOME, None),
                ]
                t += 3.2
                continue
            it = self.items[idx]
            steps += [Step(t + 1.4, it.x, it.y, None), Step(t + 1.9, it.x, it.y, idx)]
            off = 5.0 * (1 if k % 2 else -1)
            steps += [
                Step(t + 3.3, bowl.x + off, bowl.y, idx),
                Step(t + 3.8, bowl.x + off, bowl.y, None),
            ]
            it.path.append((t + 1.9, -1.0, -1.0))  # carried from here on
            it.path.append((t + 3.3, bowl.x + off, bowl.y))
            reward += 0.5 if it.kind == "block" else 0.0
            t += 3.8
        steps.append(Step(min(t + 1.4, spec.duration_s - 0.2), *HOME, None))
        return steps, reward

    def gripper_at(self, t: float) -> tuple[float, float, bool]:
        """Gripper (x, y, closed) at ``t`` by linear interpolation between waypoints."""
        prev = Step(0.0, *HOME, None)
        for st in self.steps:
            if t <= st.t:
                a = (t - prev.t) / max(st.t - prev.t, 1e-6)
                return (
                    prev.x + a * (st.x - prev.x),
                    prev.y + a * (st.y - prev.y),
                    prev.holding is not None,
                )
            prev = st
        return prev.x, prev.y, False

    def item_at(self, it: Item, t: float) -> Item:
        """The item as placed at ``t`` (following the gripper while carried)."""
        x, y = it.x, it.y
        for k in range(0, len(it.path), 2):
            t_pick, _, _ = it.path[k]
            t_drop, dx, dy = it.path[k + 1]
            if t >= t_drop:
                x, y = dx, dy
            elif t >= t_pick:
                gx, gy, _ = self.gripper_at(t)
                x, y = gx, gy
        return Item(it.label, it.kind, x, y, it.w, it.h, it.description, it.color, it.distractor)


def _rect(
    img: np.ndarray, x0: float, y0: float, x1: float, y1: float, c: tuple[int, int, int]
) -> None:
    cv2.rectangle(img, (round(x0), round(y0)), (round(x1) - 1, round(y1) - 1), c, -1, cv2.LINE_AA)


def _circ(
    img: np.ndarray, x: float, y: float, r: float, c: tuple[int, int, int], thick: int = -1
) -> None:
    cv2.circle(img, (round(x), round(y)), max(1, round(r)), c, thick, cv2.LINE_AA)


def _shade(c: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    return (min(255, int(c[0] * k)), min(255, int(c[1] * k)), min(255, int(c[2] * k)))


def draw_distractor(img: np.ndarray, it: Item) -> None:
    """Draw the distractor's shape inside its box with its colour cue."""
    assert it.distractor is not None
    shape, c = it.distractor.shape, it.color
    x0, y0, x1, y1 = it.box()
    cx, cy, w, h = it.x, it.y, it.w, it.h
    dark, black, steel, wood = _shade(c, 0.6), (30, 30, 30), (185, 185, 190), (190, 140, 80)
    if shape == "spatula":
        _rect(img, cx - 2, y0 + 0.32 * h, cx + 2, y1, wood)
        _rect(img, x0, y0, x1, y0 + 0.32 * h, c)
    elif shape in ("tape", "ball", "cup"):
        _circ(img, cx, cy, w / 2, c)
        _circ(
            img,
            cx,
            cy,
            w / 2 * (0.55 if shape == "tape" else 0.7),
            (150, 130, 100) if shape == "tape" else dark,
        )
        if shape == "ball":
            cv2.line(img, (round(x0), round(cy)), (round(x1), round(cy)), _shade(c, 1.4), 2)
            cv2.line(img, (round(cx), round(y0)), (round(cx), round(y1)), _shade(c, 1.4), 2)
    elif shape == "magnifier":
        _rect(img, cx - 3, y0 + 0.52 * h, cx + 3, y1, black)
        _circ(img, cx, y0 + w / 2, w / 2, c)
        _circ(img, cx, y0 + w / 2, w / 2 - 5, (200, 225, 235))
    elif shape in ("box", "cartridge", "bar", "console"):
        _rect(img, x0, y0, x1, y1, c)
        if shape == "box":
            _circ(img, cx, cy, h * 0.28, (245, 245, 245))
            _circ(img, cx, cy, h * 0.18, dark)
        elif shape == "cartridge":
            _rect(img, x0 + 3, y0 + 3, x1 - 3, cy, (230, 230, 230))
        elif shape == "bar":
            _rect(img, x0, y0, x0 + 6, y1, (245, 140, 30))
            _rect(img, x1 - 6, y0, x1, y1, (245, 140, 30))
            _rect(img, x0 + 10, cy - 3, x1 - 10, cy + 3, (40, 40, 180))
        else:
            cv2.line(img, (round(x0), round(cy)), (round(x1), round(cy)), black, 2)
    elif shape == "towel":
        _rect(img, x0, y0, x1, y1, c)
        for k in range(3):
            _rect(img, x0, y0 + h * (0.2 + 0.3 * k), x1, y0 + h * (0.28 + 0.3 * k), (250, 250, 250))
    elif shape in ("flashlight", "screwdriver", "dipper", "opener"):
        if shape == "flashlight":
            _rect(img, x0, y0, x1, y1, c)
            _rect(img, x0 - 1, y0, x1 + 1, y0 + 8, steel)
        elif shape == "screwdriver":
            _rect(img, x0, y0 + 0.5 * h, x1, y1, c)
            _rect(img, x0, y0 + 0.7 * h, x1, y0 + 0.78 * h, black)
            _rect(img, cx - 1.5, y0, cx + 1.5, y0 + 0.5 * h, steel)
        elif shape == "dipper":
            _rect(img, cx - 2, y0 + 0.35 * h, cx + 2, y1, wood)
            cv2.ellipse(
                img,
                (round(cx), round(y0 + 0.18 * h)),
                (round(w / 2), round(0.18 * h)),
                0,
                0,
                360,
                wood,
                -1,
                cv2.LINE_AA,
            )
            for k in range(4):
                cv2.line(
                    img,
                    (round(x0), round(y0 + 4 + 4 * k)),
                    (round(x1), round(y0 + 4 + 4 * k)),
                    _shade(wood, 0.7),
                    1,
                )
        else:
            _rect(img, x0, y0 + 0.35 * h, cx - 1, y1, black)
            _rect(img, cx + 1, y0 + 0.35 * h, x1, y1, black)
            _rect(img, x0, y0, x1, y0 + 0.35 * h, steel)
    elif shape == "sandal":
        cv2.ellipse(
            img, (round(cx), round(cy)), (round(w / 2), round(h / 2)), 0, 0, 360, c, -1, cv2.LINE_AA
        )
        for k in range(3):
            _rect(img, x0, y0 + h * (0.2 + 0.25 * k), x1, y0 + h * (0.26 + 0.25 * k), (90, 60, 40))
    elif shape == "clamp":
        cv2.ellipse(
            img,
            (round(cx), round(cy)),
            (round(w / 2 - 3), round(h / 2 - 3)),
            0,
            40,
            320,
            c,
            6,
            cv2.LINE_AA,
        )
        _rect(img, cx + 2, cy - 1.5, x1, cy + 1.5, steel)
    elif shape in ("android", "mario", "raccoon"):
        body = c if shape != "mario" else (40, 70, 200)
        _rect(img, x0 + 0.15 * w, y0 + 0.4 * h, x1 - 0.15 * w, y1, body)
        head = {"android": c, "mario": (240, 200, 170), "raccoon": (150, 100, 60)}[shape]
        _circ(img, cx, y0 + 0.22 * h, 0.3 * w, head)
        if shape == "android":
            _circ(img, cx - 0.12 * w, y0 + 0.2 * h, 1.5, (250, 250, 250))
            _circ(img, cx + 0.12 * w, y0 + 0.2 * h, 1.5, (250, 250, 250))
            cv2.line(img, (round(cx - 5), round(y0 + 3)), (round(cx - 8), round(y0)), c, 1)
            cv2.line(img, (round(cx + 5), round(y0 + 3)), (round(cx + 8), round(y0)), c, 1)
        elif shape == "mario":
            _rect(img, cx - 0.35 * w, y0, cx + 0.35 * w, y0 + 0.14 * h, (215, 30, 30))
        else:
            _rect(img, cx - 0.25 * w, y0 + 0.17 * h, cx + 0.25 * w, y0 + 0.25 * h, (40, 30, 25))
            _rect(img, x0 + 0.15 * w, y0 + 0.55 * h, x1 - 0.15 * w, y0 + 0.7 * h, (240, 140, 40))
    elif shape in ("bull", "dog"):
        cv2.ellipse(
            img,
            (round(cx - 0.08 * w), round(cy)),
            (round(0.36 * w), round(0.38 * h)),
            0,
            0,
            360,
            c,
            -1,
            cv2.LINE_AA,
        )
        _circ(img, x1 - 0.16 * w, cy, 0.3 * h, _shade(c, 0.9) if shape == "bull" else c)
        if shape == "bull":
            cv2.line(
                img,
                (round(x1 - 0.2 * w), round(cy - 0.3 * h)),
                (round(x1 - 0.05 * w), round(y0)),
                (240, 235, 220),
                2,
            )
            cv2.line(
                img,
                (round(x1 - 0.2 * w), round(cy + 0.3 * h)),
                (round(x1 - 0.05 * w), round(y1)),
                (240, 235, 220),
                2,
            )
        else:
            _circ(img, x1 - 0.16 * w, cy - 0.3 * h, 3, (200, 190, 180))
            cv2.line(
                img, (round(x0), round(cy)), (round(x0 + 0.12 * w), round(cy)), (200, 190, 180), 2
            )
    elif shape == "spoon":
        cv2.ellipse(
            img,
            (round(cx), round(y0 + 0.25 * h)),
            (round(w / 2), round(0.25 * h)),
            0,
            0,
            360,
            c,
            -1,
            cv2.LINE_AA,
        )
        cv2.ellipse(
            img,
            (round(cx), round(y0 + 0.25 * h)),
            (round(w / 2 - 3), round(0.25 * h - 3)),
            0,
            0,
            360,
            (225, 225, 220),
            -1,
            cv2.LINE_AA,
        )
        _rect(img, cx - 3, y0 + 0.45 * h, cx + 3, y1, c)
    else:
        _rect(img, x0, y0, x1, y1, c)


def render_manip(ep: ManipEpisode, t: float) -> tuple[np.ndarray, list[Item]]:
    """The top-down camera image (RGB) at ``t`` and the items as placed at ``t``."""
    img = np.zeros((MH, MW, 3), dtype=np.uint8)
    img[:] = (60, 60, 65)
    _rect(img, *TABLE, (200, 185, 160))
    for k in range(TABLE[1] + 20, TABLE[3], 40):
        cv2.line(img, (TABLE[0], k), (TABLE[2] - 1, k), (190, 175, 150), 1)
    items = [ep.item_at(it, t) for it in ep.items]
    order = sorted(range(len(items)), key=lambda i: (items[i].kind != "bowl", i))
    for i in order:
        it = items[i]
        if it.kind == "bowl":
            _circ(img, it.x + 2, it.y + 3, BOWL_R, (150, 135, 115))
            _circ(img, it.x, it.y, BOWL_R, it.color)
            _circ(img, it.x, it.y, BOWL_R - 5, _shade(it.color, 0.72))
        elif it.kind == "block":
            x0, y0, x1, y1 = it.box()
            _rect(img, x0 + 2, y0 + 2, x1 + 2, y1 + 2, (150, 135, 115))
            _rect(img, x0, y0, x1, y1, it.color)
            _rect(img, x0 + 2, y0 + 2, x1 - 5, y0 + 5, _shade(it.color, 1.25))
        else:
            draw_distractor(img, it)
    gx, gy, closed = ep.gripper_at(t)
    cv2.line(img, (160, 0), (round(gx), round(gy) - 14), (120, 125, 135), 9, cv2.LINE_AA)
    cv2.line(img, (160, 0), (round(gx), round(gy) - 14), (170, 175, 185), 5, cv2.LINE_AA)
    _circ(img, gx, gy - 8, 9, (60, 65, 75))
    spread = 6 if closed else 12
    _rect(img, gx - spread - 3, gy - 8, gx - spread, gy + 8, (40, 40, 45))
    _rect(img, gx + spread, gy - 8, gx + spread + 3, gy + 8, (40, 40, 45))
    return img, items


__all__ = ["MH", "MW", "SHAPE_SIZE", "Item", "ManipEpisode", "render_manip"]
