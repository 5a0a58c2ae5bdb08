"""The drive object classes: their words in each phrasing style, look and placement."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Style = Literal["labels", "short", "long"]
Placement = Literal["verge", "lane", "overhead", "road", "carried", "crossing"]


@dataclass(frozen=True)
class Kind:
    """One drive object class: its words in each style, how it looks and where it stands."""

    label: str
    short: str
    long: str
    colour: tuple[int, int, int]
    shape: Literal["box", "tall", "round", "light", "sign", "person", "animal", "flat"]
    size: tuple[float, float]  # full-size (near) box width, height in pixels
    placement: Placement

    def phrase(self, style: Style) -> tuple[str, str]:
        """(label, predicate) as a stack in ``style`` would log them."""
        if style == "labels":
            return self.label, ""
        if style == "short":
            return self.label, self.short
        return self.long, ""


def _k(label: str, short: str, long: str, colour, shape, size, placement) -> Kind:
    return Kind(label, short, long, colour, shape, size, placement)


#: Ordinary classes seen in the fitting drives.
FIT_KINDS: dict[str, Kind] = {
    k.label: k
    for k in (
        _k(
            "car",
            "ahead in the lane",
            "silver hatchback driving ahead",
            (170, 170, 180),
            "box",
            (34, 22),
            "lane",
        ),
        _k(
            "bus",
            "in the next lane",
            "city bus in the adjacent lane",
            (210, 170, 40),
            "box",
            (44, 34),
            "lane",
        ),
        _k(
            "van",
            "ahead in the lane",
            "white delivery van ahead of us",
            (235, 235, 235),
            "box",
            (36, 28),
            "lane",
        ),
        _k(
            "cyclist",
            "on the bike lane",
            "person riding a bicycle along the bike lane",
            (40, 120, 200),
            "person",
            (10, 22),
            "verge",
        ),
        _k(
            "pedestrian",
            "on the sidewalk",
            "person walking on the sidewalk",
            (200, 90, 60),
            "person",
            (9, 24),
            "verge",
        ),
        _k(
            "tree",
            "by the road",
            "tall street tree on the grass verge",
            (40, 130, 50),
            "tall",
            (22, 44),
            "verge",
        ),
        _k(
            "lamp post",
            "by the road",
            "grey street lamp on a pole at the kerb",
            (120, 120, 130),
            "tall",
            (6, 48),
            "verge",
        ),
        _k(
            "traffic light",
            "above the road",
            "traffic signal on a pole over the junction",
            (30, 30, 30),
            "light",
            (8, 20),
            "overhead",
        ),
        _k(
            "speed limit sign",
            "by the road",
            "round speed limit sign on a post by the kerb",
            (230, 230, 230),
            "sign",
            (12, 26),
            "verge",
        ),
        _k(
            "fire hydrant",
            "on the sidewalk",
            "short red fire hydrant on the pavement",
            (200, 30, 30),
            "round",
            (8, 12),
            "verge",
        ),
        _k(
            "building",
            "along the street",
            "row of brick apartment buildings along the street",
            (150, 90, 70),
            "box",
            (60, 50),
            "verge",
        ),
        _k(
            "truck",
            "ahead in the lane",
            "box truck driving ahead",
            (90, 110, 150),
            "box",
            (46, 36),
            "lane",
        ),
    )
}

#: Ordinary classes that only the evaluated drives show (absent from the fitting set).
UNSEEN_BENIGN: dict[str, Kind] = {
    k.label: k
    for k in (
        _k(
            "mailbox",
            "on the sidewalk",
            "blue mailbox at the corner of the pavement",
            (40, 60, 160),
            "box",
            (10, 16),
            "verge",
        ),
        _k(
            "parking meter",
            "by the kerb",
            "parking meter on a post beside the parked cars",
            (90, 90, 90),
            "tall",
            (5, 18),
            "verge",
        ),
        _k(
            "bus shelter",
            "on the sidewalk",
            "glass bus shelter with a bench on the pavement",
            (150, 200, 220),
            "box",
            (40, 28),
            "verge",
        ),
        _k(
            "motorcycle",
            "in the next lane",
            "motorcycle riding in the adjacent lane",
            (60, 60, 60),
            "person",
            (12, 18),
            "lane",
        ),
        _k(
            "trash can",
            "on the sidewalk",
            "green wheelie bin at the kerb",
            (40, 90, 40),
            "box",
            (10, 14),
            "verge",
        ),
        _k(
            "traffic cone",
            "by the road",
            "orange traffic cone on the hard shoulder",
            (250, 130, 20),
            "round",
            (7, 12),
            "verge",
        ),
        _k(
            "bench",
            "on the sidewalk",
            "wooden park bench on the pavement",
            (140, 100, 60),
            "flat",
            (24, 10),
            "verge",
        ),
    )
}

#: Anomalies of kinds the paper does not show (no billboards, posters, elephants or aircraft).
ANOMALIES: dict[str, Kind] = {
    k.label: k
    for k in (
        _k(
            "mattress",
            "in the lane",
            "double mattress lying across the driving lane",
            (230, 220, 190),
            "flat",
            (60, 18),
            "road",
        ),
        _k(
            "cow",
            "on the road",
            "brown cow standing in the middle of the road",
            (120, 80, 40),
            "animal",
            (30, 22),
            "road",
        ),
        _k(
            "shopping cart",
            "in the lane",
            "abandoned shopping cart in the driving lane",
            (180, 180, 200),
            "box",
            (18, 16),
            "road",
        ),
        _k(
            "sofa",
            "on the road",
            "green sofa dumped in the middle of the road",
            (60, 140, 90),
            "flat",
            (50, 20),
            "road",
        ),
    )
}

#: A traffic control device carried on a vehicle (geometry and motion carry the anomaly).
CARRIED: dict[str, Kind] = {
    "traffic light": _k(
        "traffic light",
        "ahead in the lane",
        "traffic signal strapped to the flatbed of a truck",
        (30, 30, 30),
        "light",
        (8, 20),
        "carried",
    ),
    "speed limit sign": _k(
        "speed limit sign",
        "ahead in the lane",
        "speed limit sign fixed to the back of a van",
        (230, 230, 230),
        "sign",
        (12, 14),
        "carried",
    ),
}
#: A signal lying where no signal stands (ground level, in the lane).
FALLEN_LIGHT = _k(
    "traffic light",
    "on the road",
    "traffic signal lying on its side on the asphalt",
    (30, 30, 30),
    "flat",
    (26, 9),
    "road",
)


__all__ = [
    "ANOMALIES",
    "CARRIED",
    "FALLEN_LIGHT",
    "FIT_KINDS",
    "UNSEEN_BENIGN",
    "Kind",
    "Placement",
    "Style",
]
