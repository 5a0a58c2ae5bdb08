"""The contextual family's classes: states in the class, situational wording, world sizes.

States are logged in the class, as real traffic-light and gesture models do, so a
label-only stack still says "red traffic light" / "police officer signalling stop".
Classes the fitting street drives have keep their label (pedestrian, truck, car, fire
hydrant, tree, lamp post, building); where a situation changes what a stack says about
an object (a pedestrian on the crosswalk, a car parked at the kerb) only the predicate
and the long phrase change. A costume is perceived as what it looks like: a person
dressed as a traffic cone is a "traffic cone", a mannequin a "pedestrian".
"""

from __future__ import annotations

from dataclasses import replace

from logscan_evalgen.kinds import FIT_KINDS, UNSEEN_BENIGN, _k

RED_LIGHT = _k(
    "red traffic light",
    "above the junction",
    "traffic signal showing a red light",
    (25, 25, 25),
    "light",
    (8, 20),
    "overhead",
)
GREEN_LIGHT = replace(
    RED_LIGHT, label="green traffic light", long="traffic signal showing a green light"
)
OFFICER_STOP = _k(
    "police officer signalling stop",
    "in the junction",
    "police officer in a hi-vis vest holding up a palm to stop traffic",
    (205, 235, 40),
    "person",
    (9, 24),
    "road",
)
OFFICER_WAVE = replace(
    OFFICER_STOP,
    label="police officer waving traffic on",
    long="police officer in a hi-vis vest waving the cars through",
)

#: Traffic cones: standing on the verge (``kinds.UNSEEN_BENIGN``'s words), on the road at
#: roadworks, and on the bed of a truck.
CONE = UNSEEN_BENIGN["traffic cone"]
CONE_ROAD = replace(CONE, short="on the road", long="orange traffic cone standing on the road")
CONE_ON_TRUCK = replace(
    CONE,
    short="ahead in the lane",
    long="orange traffic cone on the back of a truck",
    placement="carried",
)

PEDESTRIAN = FIT_KINDS["pedestrian"]  # walking along the sidewalk
PED_WAITING = replace(PEDESTRIAN, short="at the kerb", long="person waiting at the kerb")
PED_CROSSWALK = replace(
    PEDESTRIAN, short="on the crosswalk", long="person on the crosswalk in front of the car"
)
PED_LANE = replace(PEDESTRIAN, short="in the lane", long="person in the driving lane ahead")

FLATBED = replace(FIT_KINDS["truck"], long="flatbed truck driving ahead")
CAR_PARKED = replace(
    FIT_KINDS["car"], short="parked at the kerb", long="silver hatchback parked at the kerb"
)
CAR_ONCOMING = replace(
    FIT_KINDS["car"], short="in the oncoming lane", long="silver hatchback in the oncoming lane"
)
TREE, LAMP, BUILDING, HYDRANT = (
    FIT_KINDS[k] for k in ("tree", "lamp post", "building", "fire hydrant")
)

#: World size (width, height) in metres by label; costumes are person-sized.
SIZE: dict[str, tuple[float, float]] = {
    "red traffic light": (0.45, 1.1),
    "green traffic light": (0.45, 1.1),
    "police officer signalling stop": (0.6, 1.8),
    "police officer waving traffic on": (0.6, 1.8),
    "traffic cone": (0.4, 0.7),
    "pedestrian": (0.55, 1.72),
    "truck": (2.4, 3.0),
    "car": (1.8, 1.5),
    "tree": (2.8, 6.0),
    "lamp post": (0.35, 6.5),
    "building": (9.0, 10.0),
    "fire hydrant": (0.4, 0.8),
}
COSTUME = (0.8, 1.75)
#: The flatbed's bed height (what it carries stands there).
BED = 1.2

#: Every label the contextual family logs.
LABELS = frozenset(SIZE)


__all__ = [
    "BED",
    "BUILDING",
    "CAR_ONCOMING",
    "CAR_PARKED",
    "CONE",
    "CONE_ON_TRUCK",
    "CONE_ROAD",
    "COSTUME",
    "FLATBED",
    "GREEN_LIGHT",
    "HYDRANT",
    "LABELS",
    "LAMP",
    "OFFICER_STOP",
    "OFFICER_WAVE",
    "PEDESTRIAN",
    "PED_CROSSWALK",
    "PED_LANE",
    "PED_WAITING",
    "RED_LIGHT",
    "SIZE",
    "TREE",
]
