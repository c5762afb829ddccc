"""The semantic class table: CARLA 0.9.10-0.9.13 ids and colours, with mappings to other tables."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SemanticClass:
    id: int
    name: str
    rgb: tuple[int, int, int]


# CARLA's 23-class table; ids 0-12 are its legacy 13-class table (the one the paper used).
CLASSES: tuple[SemanticClass, ...] = tuple(
    SemanticClass(i, n, c)
    for i, (n, c) in enumerate(
        [
            ("Unlabeled", (0, 0, 0)),
            ("Building", (70, 70, 70)),
            ("Fence", (100, 40, 40)),
            ("Other", (55, 90, 80)),
            ("Pedestrian", (220, 20, 60)),
            ("Pole", (153, 153, 153)),
            ("RoadLine", (157, 234, 50)),
            ("Road", (128, 64, 128)),
            ("Sidewalk", (244, 35, 232)),
            ("Vegetation", (107, 142, 35)),
            ("Vehicles", (0, 0, 142)),
            ("Wall", (102, 102, 156)),
            ("TrafficSign", (220, 220, 0)),
            ("Sky", (70, 130, 180)),
            ("Ground", (81, 0, 81)),
            ("Bridge", (150, 100, 100)),
            ("RailTrack", (230, 150, 140)),
            ("GuardRail", (180, 165, 180)),
            ("TrafficLight", (250, 170, 30)),
            ("Static", (110, 190, 160)),
            ("Dynamic", (170, 120, 50)),
            ("Water", (45, 60, 150)),
            ("Terrain", (145, 170, 100)),
        ]
    )
)

ID = {c.name: c.id for c in CLASSES}
N_CLASSES = len(CLASSES)

# Classes a town must show (DESIGN.md).
REQUIRED = (
    "Building",
    "Fence",
    "Pedestrian",
    "Pole",
    "RoadLine",
    "Road",
    "Sidewalk",
    "Vegetation",
    "Vehicles",
    "Wall",
    "TrafficSign",
    "Sky",
    "TrafficLight",
    "Terrain",
)

# To CARLA's legacy 13-class table: classes added after 0.9.9 fold into their nearest old one.
TO_LEGACY13 = {
    **{i: i for i in range(13)},
    ID["Sky"]: ID["Unlabeled"],
    ID["Ground"]: ID["Other"],
    ID["Bridge"]: ID["Other"],
    ID["RailTrack"]: ID["Other"],
    ID["GuardRail"]: ID["Fence"],
    ID["TrafficLight"]: ID["Pole"],
    ID["Static"]: ID["Other"],
    ID["Dynamic"]: ID["Other"],
    ID["Water"]: ID["Other"],
    ID["Terrain"]: ID["Vegetation"],
}

# To Cityscapes trainIds (19 classes, 255 = ignore). RoadLine is painted road in Cityscapes.
CITYSCAPES_IGNORE = 255
TO_CITYSCAPES = {
    ID["Unlabeled"]: 255,
    ID["Building"]: 2,
    ID["Fence"]: 4,
    ID["Other"]: 255,
    ID["Pedestrian"]: 11,
    ID["Pole"]: 5,
    ID["RoadLine"]: 0,
    ID["Road"]: 0,
    ID["Sidewalk"]: 1,
    ID["Vegetation"]: 8,
    ID["Vehicles"]: 13,
    ID["Wall"]: 3,
    ID["TrafficSign"]: 7,
    ID["Sky"]: 10,
    ID["Ground"]: 255,
    ID["Bridge"]: 255,
    ID["RailTrack"]: 255,
    ID["GuardRail"]: 255,
    ID["TrafficLight"]: 6,
    ID["Static"]: 255,
    ID["Dynamic"]: 255,
    ID["Water"]: 255,
    ID["Terrain"]: 9,
}

PALETTE = np.array([c.rgb for c in CLASSES], dtype=np.uint8)


def lookup(mapping: dict[int, int]) -> np.ndarray:
    """A 256-entry uint8 lookup table for `mapping` (ids outside the table map to 255)."""
    table = np.full(256, 255, dtype=np.uint8)
    for src, dst in mapping.items():
        table[src] = dst
    return table


def colorize(labels: np.ndarray) -> np.ndarray:
    """(H, W) uint8 class ids -> (H, W, 3) uint8 CARLA colours."""
    if labels.dtype != np.uint8 or labels.ndim != 2:
        raise ValueError(f"labels must be (H, W) uint8, got {labels.dtype} {labels.shape}")
    if labels.max(initial=0) >= N_CLASSES:
        raise ValueError(f"label id {int(labels.max())} is not in the {N_CLASSES}-class table")
    return PALETTE[labels]


def table() -> list[dict]:
    """The class table as stored in a dataset's info.json."""
    return [{"id": c.id, "name": c.name, "rgb": list(c.rgb)} for c in CLASSES]
