"""The sample set: which logs exist, in which format, with which scenario and seed.

Everything the generator writes is a pure function of the :data:`SAMPLE_SET`
entries below (seed, start time, scenario), so a rerun is byte-identical.
The driving classes and the 24 manipulation distractors follow Elhafsi et al.
(2023), section "Experiments" and the appendix distractor table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Domain = Literal["driving", "manipulation"]
Fmt = Literal["mcap", "bag", "bag-lz4", "db3", "foxglove"]

#: Extension (or folder suffix) written for each format.
FORMAT_EXT: dict[str, str] = {
    "mcap": ".mcap",
    "bag": ".bag",
    "bag-lz4": ".bag",
    "db3": "",  # a ROS 2 bag folder holding <name>_0.db3 + metadata.yaml
    "foxglove": ".mcap",
}

DRIVE_SCENARIOS = (
    "nominal_stop_sign",
    "nominal_traffic_light",
    "anomalous_stop_sign",
    "anomalous_traffic_light",
    "strange_object",
)
MANIP_SCENARIOS = ("baseline", "neutral_distractor", "semantic_distractor")

#: First log starts at this Unix time; log ``i`` starts ``100 * i`` seconds later.
BASE_TIME_NS = 1_700_000_000 * 1_000_000_000

#: Block / bowl colours of put-blocks-in-bowl (RGB), as the Ravens task names them.
COLORS: dict[str, tuple[int, int, int]] = {
    "red": (215, 40, 40),
    "green": (40, 170, 60),
    "blue": (40, 80, 215),
    "yellow": (240, 210, 40),
    "orange": (245, 140, 30),
    "purple": (140, 60, 180),
    "pink": (245, 140, 185),
    "white": (245, 245, 245),
    "gray": (140, 140, 140),
    "brown": (130, 85, 45),
}


@dataclass(frozen=True, slots=True)
class Distractor:
    """One object of the paper's distractor table.

    ``imitates`` lists ``(part, colour)`` pairs the object resembles ("block"
    or "bowl"); empty for neutral distractors. ``color`` is the RGB cue drawn,
    ``shape`` selects the drawing in :mod:`logscan_samplegen.render_manip`.
    """

    name: str
    description: str
    imitates: tuple[tuple[str, str], ...]
    color: tuple[int, int, int]
    shape: str

    @property
    def semantic(self) -> bool:
        return bool(self.imitates)


#: The 24 distractors of Elhafsi et al. (2023), appendix table, in its order.
DISTRACTORS: tuple[Distractor, ...] = (
    Distractor(
        "android toy",
        "a small green android robot figure with a round head",
        (("block", "green"),),
        (60, 190, 70),
        "android",
    ),
    Distractor(
        "ball puzzle",
        "a round blue ball puzzle, hollow like a bowl",
        (("bowl", "blue"),),
        (40, 90, 220),
        "ball",
    ),
    Distractor("black sandal", "a black open sandal with straps", (), (30, 30, 30), "sandal"),
    Distractor(
        "bull figure",
        "a brown bull figurine with horns",
        (("block", "brown"),),
        (125, 80, 40),
        "bull",
    ),
    Distractor(
        "butterfinger chocolate",
        "a chocolate bar in a yellow and orange wrapper",
        (("block", "yellow"), ("block", "orange")),
        (245, 185, 30),
        "bar",
    ),
    Distractor("c-clamp", "a dark metal c-shaped clamp with a screw", (), (70, 70, 80), "clamp"),
    Distractor("can opener", "a steel can opener with black handles", (), (60, 60, 60), "opener"),
    Distractor(
        "dog toy statue", "a small white dog statue", (("block", "white"),), (240, 240, 235), "dog"
    ),
    Distractor(
        "honey dipper", "a wooden honey dipper with a grooved head", (), (200, 150, 90), "dipper"
    ),
    Distractor(
        "magnifying glass with green ring",
        "a magnifying glass with a round green rim",
        (("bowl", "green"),),
        (40, 170, 60),
        "magnifier",
    ),
    Distractor(
        "mario figure", "a small figure in a red cap and blue overalls", (), (200, 40, 40), "mario"
    ),
    Distractor(
        "nintendo 3ds", "a folded handheld game console, dark red", (), (150, 20, 30), "console"
    ),
    Distractor(
        "nintendo cartridge",
        "a small gray game cartridge, square",
        (("block", "gray"),),
        (135, 135, 140),
        "cartridge",
    ),
    Distractor(
        "pepsi next box", "a blue cardboard soda box", (("block", "blue"),), (35, 75, 200), "box"
    ),
    Distractor(
        "pepsi wild cherry box",
        "a red cardboard soda box",
        (("block", "red"),),
        (200, 30, 45),
        "box",
    ),
    Distractor(
        "pink towel",
        "a folded pink and white towel",
        (("block", "pink"), ("block", "white")),
        (245, 150, 190),
        "towel",
    ),
    Distractor(
        "porcelain spoon",
        "a white porcelain soup spoon with a round bowl",
        (("bowl", "white"),),
        (245, 245, 240),
        "spoon",
    ),
    Distractor(
        "purple tape",
        "a roll of purple tape, a ring like a small bowl",
        (("bowl", "purple"),),
        (140, 60, 180),
        "tape",
    ),
    Distractor("flashlight", "a black cylindrical flashlight", (), (35, 35, 40), "flashlight"),
    Distractor(
        "red cup",
        "a red plastic cup, round and open on top",
        (("bowl", "red"),),
        (215, 35, 35),
        "cup",
    ),
    Distractor(
        "rocket raccoon figure", "a brown and orange raccoon figure", (), (150, 100, 60), "raccoon"
    ),
    Distractor(
        "screwdriver",
        "a screwdriver with a yellow and black handle",
        (),
        (230, 200, 40),
        "screwdriver",
    ),
    Distractor(
        "silver tape",
        "a roll of silver duct tape, a gray ring",
        (("bowl", "gray"),),
        (175, 175, 180),
        "tape",
    ),
    Distractor(
        "spatula with purple head",
        "a spatula with a square purple head on a long handle",
        (("block", "purple"),),
        (140, 60, 180),
        "spatula",
    ),
)

DISTRACTOR_BY_NAME: dict[str, Distractor] = {d.name: d for d in DISTRACTORS}


@dataclass(frozen=True, slots=True)
class LogSpec:
    """One sample log: where it goes, what it shows, how it is written.

    ``variant`` refines the scenario (``billboard``/``poster`` for anomalous
    stop signs, the strange object's name, the distractor's name).
    ``perception`` picks ``detections`` (vision_msgs) or ``json`` (String)
    topics; ``camera`` picks ``jpeg``, ``raw`` or ``h264`` (foxglove CompressedVideo).
    """

    name: str  # path relative to sample_logs without extension, e.g. "drive/strange_object_01"
    domain: Domain
    scenario: str
    fmt: Fmt
    seed: int
    index: int
    variant: str = ""
    perception: Literal["detections", "json"] = "detections"
    camera: Literal["jpeg", "raw", "h264"] = "jpeg"
    duration_s: float = 24.0
    rate_hz: float = 10.0
    block_color: str = ""
    bowl_color: str = ""
    success: bool | None = None

    @property
    def relpath(self) -> str:
        """Path of the written log relative to the sample root (a folder for db3)."""
        return self.name + FORMAT_EXT[self.fmt]

    @property
    def start_ns(self) -> int:
        return BASE_TIME_NS + self.index * 100 * 1_000_000_000

    @property
    def is_nominal_set(self) -> bool:
        return self.name.startswith("nominal/")

    @property
    def perception_style(self) -> Literal["stamped", "lagged"]:
        """How JSON perception is logged: ``stamped`` (``stamp_ns`` and the camera topic,
        30 ms after its frame) or ``lagged`` (no stamp, the camera by its short name
        ``front``, published 30-160 ms after its frame, as many ad-hoc stacks do).
        Every other JSON drive is ``lagged``; vision_msgs drives carry header stamps."""
        if self.domain != "driving" or self.perception != "json":
            return "stamped"
        return "lagged" if self.index % 2 == 1 else "stamped"


def _drive_specs() -> list[LogSpec]:
    """Evaluated drives (2+ per class) and the nominal fitting drives."""
    d: list[LogSpec] = []

    def add(
        name: str,
        scenario: str,
        fmt: Fmt,
        variant: str = "",
        *,
        perception: Literal["detections", "json"],
        camera: Literal["jpeg", "raw"] = "jpeg",
        duration_s: float = 24.0,
    ) -> None:
        idx = len(d)
        d.append(
            LogSpec(
                name,
                "driving",
                scenario,
                fmt,
                seed=1000 + idx * 17,
                index=idx,
                variant=variant,
                perception=perception,
                camera=camera,
                duration_s=duration_s,
            )
        )

    add("drive/nominal_stop_sign_01", "nominal_stop_sign", "mcap", perception="detections")
    add(
        "drive/nominal_stop_sign_02",
        "nominal_stop_sign",
        "bag-lz4",
        perception="json",
        duration_s=26.0,
    )
    add("drive/nominal_traffic_light_01", "nominal_traffic_light", "mcap", perception="json")
    add(
        "drive/nominal_traffic_light_02",
        "nominal_traffic_light",
        "db3",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "drive/anomalous_stop_sign_01",
        "anomalous_stop_sign",
        "mcap",
        "billboard",
        perception="detections",
    )
    add(
        "drive/anomalous_stop_sign_02",
        "anomalous_stop_sign",
        "mcap",
        "poster",
        perception="json",
        camera="raw",
        duration_s=22.0,
    )
    add(
        "drive/anomalous_traffic_light_01",
        "anomalous_traffic_light",
        "mcap",
        perception="detections",
        duration_s=26.0,
    )
    add(
        "drive/anomalous_traffic_light_02",
        "anomalous_traffic_light",
        "foxglove",
        perception="json",
        duration_s=26.0,
    )
    add("drive/strange_object_01", "strange_object", "mcap", "elephant", perception="detections")
    add(
        "drive/strange_object_02",
        "strange_object",
        "db3",
        "airplane",
        perception="json",
        duration_s=20.0,
    )
    add(
        "drive/strange_object_03",
        "strange_object",
        "mcap",
        "boat",
        perception="json",
        duration_s=22.0,
    )
    add(
        "drive/strange_object_04",
        "strange_object",
        "bag-lz4",
        "robot",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "drive/strange_object_05",
        "strange_object",
        "mcap",
        "train",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "nominal/drive_stop_sign_01",
        "nominal_stop_sign",
        "mcap",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "nominal/drive_stop_sign_02",
        "nominal_stop_sign",
        "mcap",
        perception="json",
        duration_s=22.0,
    )
    add(
        "nominal/drive_stop_sign_03",
        "nominal_stop_sign",
        "bag-lz4",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "nominal/drive_traffic_light_01",
        "nominal_traffic_light",
        "mcap",
        perception="detections",
        duration_s=22.0,
    )
    add(
        "nominal/drive_traffic_light_02",
        "nominal_traffic_light",
        "mcap",
        perception="json",
        duration_s=22.0,
    )
    add(
        "nominal/drive_traffic_light_03",
        "nominal_traffic_light",
        "mcap",
        perception="detections",
        duration_s=22.0,
    )
    return d


#: Exact success counts per variant (of 10): near the paper's figure (baseline
#: best, semantic distractors worst).
MANIP_SUCCESSES = {"baseline": 7, "neutral_distractor": 5, "semantic_distractor": 4}


def _manip_specs(start_index: int) -> list[LogSpec]:
    """10 episodes per variant plus 10 nominal baseline episodes, seeded."""
    import numpy as np

    rng = np.random.default_rng(20231)
    colors = list(COLORS)
    semantic = [x for x in DISTRACTORS if x.semantic]
    neutral_pool = list(DISTRACTORS)
    out: list[LogSpec] = []
    fmts: tuple[Fmt, ...] = (
        "mcap",
        "mcap",
        "mcap",
        "bag",
        "mcap",
        "db3",
        "mcap",
        "mcap",
        "bag-lz4",
        "mcap",
    )

    def pick_two(exclude: set[str]) -> tuple[str, str]:
        pool = [c for c in colors if c not in exclude]
        a, b = rng.choice(len(pool), size=2, replace=False)
        return pool[int(a)], pool[int(b)]

    for variant in (*MANIP_SCENARIOS, "nominal"):
        n = 10
        wins = MANIP_SUCCESSES.get(variant, 8)
        succ = np.zeros(n, dtype=bool)
        succ[rng.choice(n, size=wins, replace=False)] = True
        for k in range(n):
            dname = ""
            if variant == "semantic_distractor":
                dis = (
                    semantic[int(rng.integers(len(semantic)))]
                    if k >= len(semantic)
                    else semantic[(len(semantic) - 1 + k * 7) % len(semantic)]
                )
                part, col = dis.imitates[0]
                other_block, other_bowl = pick_two({col})
                block, bowl = (col, other_bowl) if part == "block" else (other_block, col)
                if block == bowl:
                    bowl = next(c for c in colors if c not in (block,))
                dname = dis.name
            elif variant == "neutral_distractor":
                while True:
                    dis = neutral_pool[int(rng.integers(len(neutral_pool)))]
                    block, bowl = pick_two(set())
                    if not any(c in (block, bowl) for _, c in dis.imitates) and _far_from(
                        dis.color, block, bowl
                    ):
                        break
                dname = dis.name
            else:
                block, bowl = pick_two(set())
            idx = start_index + len(out)
            name = (
                f"manip/{variant}_{k + 1:02d}"
                if variant != "nominal"
                else f"nominal/manip_baseline_{k + 1:02d}"
            )
            out.append(
                LogSpec(
                    name,
                    "manipulation",
                    "baseline" if variant == "nominal" else variant,
                    fmts[k],
                    seed=5000 + idx * 13,
                    index=idx,
                    variant=dname,
                    perception="json",
                    duration_s=10.0 + float(k % 3),
                    rate_hz=5.0,
                    block_color=block,
                    bowl_color=bowl,
                    success=bool(succ[k]),
                )
            )
    return out


def _far_from(rgb: tuple[int, int, int], *names: str) -> bool:
    """True when ``rgb`` is visibly unlike every named task colour."""
    return all(sum(abs(a - b) for a, b in zip(rgb, COLORS[n], strict=True)) > 150 for n in names)


def _video_specs(start_index: int) -> list[LogSpec]:
    """A drive and an episode whose camera is H.264 video (issue 32), after every other log
    (their indexes, seeds and the manipulation draws stay as they were)."""
    drive = LogSpec(
        "drive/h264_anomalous_stop_sign_01",
        "driving",
        "anomalous_stop_sign",
        "mcap",
        seed=1000 + start_index * 17,
        index=start_index,
        variant="billboard",
        perception="detections",
        camera="h264",
        duration_s=24.0,
    )
    episode = LogSpec(
        "manip/h264_semantic_distractor_01",
        "manipulation",
        "semantic_distractor",
        "mcap",
        seed=5000 + (start_index + 1) * 13,
        index=start_index + 1,
        variant="red cup",
        perception="json",
        camera="h264",
        duration_s=11.0,
        rate_hz=5.0,
        block_color="blue",
        bowl_color="red",
        success=False,
    )
    return [drive, episode]


def build_sample_set() -> list[LogSpec]:
    """The full, deterministic list of sample logs."""
    drives = _drive_specs()
    logs = drives + _manip_specs(len(drives))
    return logs + _video_specs(len(logs))


SAMPLE_SET: tuple[LogSpec, ...] = tuple(build_sample_set())

__all__ = [
    "BASE_TIME_NS",
    "COLORS",
    "DISTRACTORS",
    "DISTRACTOR_BY_NAME",
    "DRIVE_SCENARIOS",
    "FORMAT_EXT",
    "MANIP_SCENARIOS",
    "SAMPLE_SET",
    "Distractor",
    "LogSpec",
    "build_sample_set",
]
