"""`simdata export DIR --format cityscapes --out OUT`: a dataset in Cityscapes' layout.

What segmentation toolchains that read Cityscapes (torchvision, mmsegmentation) expect:

    OUT/leftImg8bit/SPLIT/CITY/CITY_SEQ_FRAME_leftImg8bit.png           every frame's RGB
    OUT/leftImg8bit_sequence/SPLIT/CITY/CITY_SEQ_FRAME_leftImg8bit.png  the same frames, as
                                                                         sequences (previous frames)
    OUT/gtFine/SPLIT/CITY/CITY_SEQ_FRAME_gtFine_labelIds.png            Cityscapes label ids
    OUT/gtFine/SPLIT/CITY/CITY_SEQ_FRAME_gtFine_instanceIds.png         id * 1000 + instance for
                                                                         classes with instances
    OUT/gtFine/SPLIT/CITY/CITY_SEQ_FRAME_gtFine_color.png               Cityscapes colours

A town is a city and keeps its split; an episode is a sequence (SEQ its number) and FRAME
the frame index, so the frame before CITY_SEQ_FRAME is CITY_SEQ_(FRAME-1). Every frame of
ours is annotated, so leftImg8bit and leftImg8bit_sequence hold the same images (hard
links where the file system allows). CARLA's classes map to Cityscapes' label ids by
CITYSCAPES_ID; Vehicles pixels take their actor's type (car, truck, bus, motorcycle,
bicycle) from frames.jsonl through the instance ids. A two-wheeler's rider is labelled
with the vehicle, as CARLA does, so it exports as the motorcycle or bicycle, not rider.
`OUT/simdata.json` records the source dataset and the mapping.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from simdata import classes
from simdata.dataset import FRAME_PNG, RGB_DIR, Dataset, write_png
from simdata.folders import move_into_place, staging_dir

FORMATS = ("cityscapes",)

# Cityscapes' label table (id: name, colour, has instances), the ids of its gtFine labelIds.
CITYSCAPES_LABELS: dict[int, tuple[str, tuple[int, int, int], bool]] = {
    0: ("unlabeled", (0, 0, 0), False),
    4: ("static", (0, 0, 0), False),
    5: ("dynamic", (111, 74, 0), False),
    6: ("ground", (81, 0, 81), False),
    7: ("road", (128, 64, 128), False),
    8: ("sidewalk", (244, 35, 232), False),
    10: ("rail track", (230, 150, 140), False),
    11: ("building", (70, 70, 70), False),
    12: ("wall", (102, 102, 156), False),
    13: ("fence", (190, 153, 153), False),
    14: ("guard rail", (180, 165, 180), False),
    15: ("bridge", (150, 100, 100), False),
    17: ("pole", (153, 153, 153), False),
    19: ("traffic light", (250, 170, 30), False),
    20: ("traffic sign", (220, 220, 0), False),
    21: ("vegetation", (107, 142, 35), False),
    22: ("terrain", (152, 251, 152), False),
    23: ("sky", (70, 130, 180), False),
    24: ("person", (220, 20, 60), True),
    25: ("rider", (255, 0, 0), True),
    26: ("car", (0, 0, 142), True),
    27: ("truck", (0, 0, 70), True),
    28: ("bus", (0, 60, 100), True),
    32: ("motorcycle", (0, 0, 230), True),
    33: ("bicycle", (119, 11, 32), True),
}
CITYSCAPES_BY_NAME = {name: i for i, (name, _, _) in CITYSCAPES_LABELS.items()}

# Our (CARLA) class -> Cityscapes label id. RoadLine is painted road in Cityscapes.
CITYSCAPES_ID = {
    "Unlabeled": 0,
    "Building": 11,
    "Fence": 13,
    "Other": 4,
    "Pedestrian": 24,
    "Pole": 17,
    "RoadLine": 7,
    "Road": 7,
    "Sidewalk": 8,
    "Vegetation": 21,
    "Vehicles": 26,
    "Wall": 12,
    "TrafficSign": 20,
    "Sky": 23,
    "Ground": 6,
    "Bridge": 15,
    "RailTrack": 10,
    "GuardRail": 14,
    "TrafficLight": 19,
    "Static": 4,
    "Dynamic": 5,
    "Water": 4,
    "Terrain": 22,
}
# An actor's type (frames.jsonl) -> the Cityscapes label its pixels take
ACTOR_TYPE_ID = {
    "passenger": 26,
    "van": 26,
    "taxi": 26,
    "truck": 27,
    "trailer": 27,
    "bus": 28,
    "coach": 28,
    "motorcycle": 32,
    "moped": 32,
    "bicycle": 33,
    "pedestrian": 24,
}

_LOOKUP = np.zeros(256, np.uint8)
for _c in classes.CLASSES:
    _LOOKUP[_c.id] = CITYSCAPES_ID[_c.name]
_COLOURS = np.zeros((256, 3), np.uint8)
for _i, (_, _rgb, _) in CITYSCAPES_LABELS.items():
    _COLOURS[_i] = _rgb


def _actor_label(actor: dict) -> int:
    kind = actor.get("type", "")
    if kind in ACTOR_TYPE_ID:
        return ACTOR_TYPE_ID[kind]
    return CITYSCAPES_ID[actor["class"]]


def frame_ids(
    labels: np.ndarray, instances: np.ndarray | None, actors: list[dict]
) -> tuple[np.ndarray, np.ndarray]:
    """(labelIds (H, W) uint8, instanceIds (H, W) uint16) of one frame: Cityscapes label ids,
    with each actor's pixels by its type, and id * 1000 + k for the k-th actor (from 0, in
    frames.jsonl order) of a class that has instances, the label id elsewhere."""
    label_ids = _LOOKUP[labels]
    instance_ids = label_ids.astype(np.uint16)
    if instances is not None and actors:
        count: dict[int, int] = {}
        lut = np.zeros(int(instances.max()) + 1, np.int64) if instances.size else np.zeros(1, np.int64)
        ids = np.zeros_like(lut)
        for actor in actors:
            if actor["instance"] < len(lut):
                label = _actor_label(actor)
                k = count.get(label, 0)
                count[label] = k + 1
                lut[actor["instance"]] = label
                ids[actor["instance"]] = label * 1000 + k
        mask = instances > 0
        label_ids = np.where(mask & (lut[instances] > 0), lut[instances], label_ids).astype(np.uint8)
        instance_ids = np.where(mask & (ids[instances] > 0), ids[instances], label_ids).astype(np.uint16)
    return label_ids, instance_ids


def colour(label_ids: np.ndarray) -> np.ndarray:
    """Cityscapes' colours for a labelIds image: (H, W, 3) uint8 RGB."""
    return _COLOURS[label_ids]


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def _write_export(dataset: Dataset, root: Path, tmp: Path, counts: dict[str, int]) -> None:
    for episode in dataset.episodes():
        city, seq = episode.town, int("".join(ch for ch in episode.name if ch.isdigit()) or 0)
        folders = {
            name: tmp / name / episode.split / city
            for name in ("leftImg8bit", "leftImg8bit_sequence", "gtFine")
        }
        for folder in folders.values():
            folder.mkdir(parents=True, exist_ok=True)
        layers = ("labels", "instances") if episode.format_version >= 2 else ("labels",)
        for index, meta in enumerate(Dataset.frames_meta(episode)):
            stem = f"{city}_{seq:06d}_{index:06d}"
            src = episode.path / RGB_DIR / FRAME_PNG.format(index=index)
            _link_or_copy(src, folders["leftImg8bit"] / f"{stem}_leftImg8bit.png")
            _link_or_copy(src, folders["leftImg8bit_sequence"] / f"{stem}_leftImg8bit.png")
            frame = Dataset.load_frame(episode, index, layers)
            label_ids, instance_ids = frame_ids(
                frame["labels"], frame.get("instances"), meta.get("actors", [])
            )
            gt = folders["gtFine"]
            write_png(gt / f"{stem}_gtFine_labelIds.png", label_ids)
            write_png(gt / f"{stem}_gtFine_instanceIds.png", instance_ids)
            write_png(gt / f"{stem}_gtFine_color.png", colour(label_ids))
            counts[episode.split] = counts.get(episode.split, 0) + 1
    mapping = {c: CITYSCAPES_LABELS[i][0] for c, i in CITYSCAPES_ID.items()}
    (tmp / "simdata.json").write_text(
        json.dumps(
            {
                "source": str(root.resolve().name),
                "format_version": dataset.info.format_version,
                "frames": counts,
                "classes_to_cityscapes": mapping,
                "actor_types_to_cityscapes": {t: CITYSCAPES_LABELS[i][0] for t, i in ACTOR_TYPE_ID.items()},
            },
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )


def export_cityscapes(root: str | Path, out: str | Path) -> dict[str, int]:
    """Write the dataset at `root` into `out` in Cityscapes' layout; returns frames per split.

    `out` must not exist yet; it is built under a temporary name and appears only complete."""
    root, out = Path(root), Path(out)
    dataset = Dataset(root)
    if out.exists():
        raise FileExistsError(f"{out} already exists; choose another --out or remove it")
    counts: dict[str, int] = {}
    tmp = staging_dir(out)
    try:
        _write_export(dataset, root, tmp, counts)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    move_into_place(tmp, out)
    return counts


def export(root: str | Path, out: str | Path, fmt: str = "cityscapes") -> dict[str, int]:
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; use one of {', '.join(FORMATS)}")
    return export_cityscapes(root, out)
