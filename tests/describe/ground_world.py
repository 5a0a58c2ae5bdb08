"""A pinhole camera over a ground plane: the boxes a forward camera sees of things standing
and moving on the road, for the relations stage's motion and association tests."""

from __future__ import annotations

from collections.abc import Mapping

from logscan.describe.base import DescribeContext
from logscan.describe.tracking import Camera
from logscan.records import Box, LogInfo, SceneObject

W, H, HORIZON, F, CAM_H = 192, 128, 0.4 * 128, 150.0, 1.4
CAM = Camera(W, H, HORIZON, F)


def project(x: float, z: float, width: float, height: float) -> tuple[float, float, float, float]:
    """The image box of an upright object standing on the ground at lateral ``x``, depth ``z``."""
    bottom = HORIZON + F * CAM_H / z
    cx = W / 2 + F * x / z
    w, h = F * width / z, F * height / z
    return (cx - w / 2, bottom - h, cx + w / 2, bottom)


class World:
    """Objects on a ground plane seen by a forward camera at ``ego_z`` (metres)."""

    def __init__(self, things: dict[str, tuple[float, float, float, float, float, float]]):
        # id -> (x, z, width, height, vx, vz)
        self.things = things

    def boxes(self, t: float, ego_speed: float) -> dict[str, tuple[float, float, float, float]]:
        ego = ego_speed * t
        out = {}
        for tid, (x, z, w, h, vx, vz) in self.things.items():
            if z + vz * t - ego > 2.0:
                out[tid] = project(x + vx * t, z + vz * t - ego, w, h)
        return out


def objects(
    boxes: Mapping[str, Box], labels: Mapping[str, str], ids: bool
) -> tuple[SceneObject, ...]:
    """The boxes as detected objects, with their keys as logged track ids where ``ids``."""
    return tuple(
        SceneObject(labels[k], "", b, 0.9, {}, k if ids else None) for k, b in boxes.items()
    )


STREET = World(
    {
        "tree": (-5.0, 26.0, 1.5, 4.0, 0.0, 0.0),
        "lamp": (4.5, 22.0, 0.3, 4.5, 0.0, 0.0),
        "hydrant": (4.0, 18.0, 0.4, 0.7, 0.0, 0.0),
        "bin": (-4.5, 20.0, 0.6, 1.0, 0.0, 0.0),
        "walker": (4.5, 16.0, 0.5, 1.7, 0.0, -1.4),  # along the kerb, towards the car
        "crosser": (2.0, 20.0, 0.5, 1.7, -1.4, 0.0),  # across the road
    }
)
LABELS = {
    "tree": "tree",
    "lamp": "lamp post",
    "hydrant": "fire hydrant",
    "bin": "trash can",
    "walker": "pedestrian",
    "crosser": "pedestrian",
}


def context() -> DescribeContext:
    return DescribeContext(LogInfo("log.mcap", "mcap-ros2", 0, 10**10, ()))
