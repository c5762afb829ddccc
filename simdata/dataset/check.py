"""`simdata check`: validate a dataset and count what is in it."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from simdata import classes
from simdata.dataset import (
    DEPTH_DIR,
    EPISODE_JSON,
    EPISODES_DIR,
    FRAME_PNG,
    FRAMES_JSONL,
    INSTANCES_DIR,
    LABELS_DIR,
    RGB_DIR,
    SPLITS,
    Dataset,
)


@dataclass
class Report:
    problems: list[str] = field(default_factory=list)
    frames: dict[str, int] = field(default_factory=dict)
    frames_per_town: dict[str, int] = field(default_factory=dict)
    weather: dict[str, int] = field(default_factory=dict)
    # split -> class name -> share of pixels
    class_share: dict[str, dict[str, float]] = field(default_factory=dict)
    # split -> frames holding an annotated vehicle within NEAR_VEHICLE_M of the ego
    near_vehicle_frames: dict[str, int] = field(default_factory=dict)
    # vehicle type -> frames it is annotated in (one count per actor and frame)
    vehicle_types: dict[str, int] = field(default_factory=dict)
    # episodes: in all, with a turn or a stop at a red light, moving at frame 0
    episodes: int = 0
    episodes_turn_or_red_stop: int = 0
    episodes_moving_at_start: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


ACTOR_CLASSES = ("Vehicles", "Pedestrian")
# the lines of format_report about the streets, which the view page repeats
STREET_LINES = ("classes of train", "frames with a vehicle", "episodes:", "vehicle types")
NEAR_VEHICLE_M = 50.0
TURN_DEG = 60.0  # an episode turns when the ego's heading spans more than this
MOVING_MPS = 3.0  # ... and is moving at frame 0 above this speed
RED_STOP_M = 20.0  # a stop (< 0.5 m/s) this close to a red light is a stop at a red light


def drive_summary(frames_meta: list[dict[str, Any]]) -> dict[str, bool]:
    """What the ego did in an episode: turned, stopped at a red light, moved at frame 0."""
    egos = [m.get("ego", {}) for m in frames_meta]
    yaw = np.unwrap([float(e.get("yaw", 0.0)) for e in egos]) if egos else np.zeros(0)
    turned = bool(len(yaw)) and math.degrees(float(yaw.max() - yaw.min())) > TURN_DEG
    lights = [e.get("next_light") or {} for e in egos]
    red_stop = any(
        float(e.get("speed_mps", 1.0)) < 0.5
        and light.get("state", "") in ("r", "R")
        and float(light.get("distance_m", 1e9)) < RED_STOP_M
        for e, light in zip(egos, lights, strict=True)
    )
    moving = bool(egos) and float(egos[0].get("speed_mps", 0.0)) > MOVING_MPS
    return {"turned": turned, "red_stop": red_stop, "moving_at_start": moving}


def near_vehicle(meta: dict[str, Any]) -> bool:
    """Whether a frame holds an annotated vehicle within NEAR_VEHICLE_M of the ego."""
    ego = meta.get("ego", {}).get("center", [0.0, 0.0])
    return any(
        a.get("class") == "Vehicles"
        and math.dist(a.get("box3d", {}).get("center", [1e9, 1e9])[:2], ego[:2]) <= NEAR_VEHICLE_M
        for a in meta.get("actors", [])
    )


GROUND_CLASSES = ("Road", "RoadLine", "Sidewalk", "Terrain")


def sky_under_ground(labels: np.ndarray) -> int:
    """Sky pixels with a ground pixel (road, paint, sidewalk, terrain) above them in their
    column: cracks in the world. All ground lies below the horizon, and below a ground pixel
    in the image is nearer ground, so a watertight world has none."""
    ground_above = np.maximum.accumulate(np.isin(labels, [classes.ID[c] for c in GROUND_CLASSES]), axis=0)
    return int((ground_above & (labels == classes.ID["Sky"])).sum())


def verify_instances(labels: np.ndarray, instances: np.ndarray, actors: list[dict[str, Any]]) -> list[str]:
    """What breaks the annotation rule in one frame: every Vehicles or Pedestrian pixel has the
    instance id of one actor listed in `actors` with that class, no other pixel has an id, and
    each listed actor's `pixels` is its number of instance pixels. [] when all holds."""
    problems = []
    actor_class = np.isin(labels, [classes.ID[c] for c in ACTOR_CLASSES])
    unowned = int((actor_class & (instances == 0)).sum())
    if unowned:
        problems.append(f"{unowned} Vehicles/Pedestrian pixel(s) with no instance id")
    stray = int((~actor_class & (instances > 0)).sum())
    if stray:
        problems.append(f"{stray} pixel(s) with an instance id but not of class Vehicles/Pedestrian")
    listed = {a.get("instance"): a for a in actors}
    pairs, counts = np.unique(
        instances[instances > 0].astype(np.int64) * 256 + labels[instances > 0], return_counts=True
    )
    seen: dict[int, int] = {}
    for pair, count in zip(pairs.tolist(), counts.tolist(), strict=True):
        iid, cid = divmod(pair, 256)
        seen[iid] = seen.get(iid, 0) + count
        actor = listed.get(iid)
        if actor is None:
            problems.append(f"instance {iid} ({count} px) is not listed in frames.jsonl")
        elif classes.ID.get(actor.get("class")) != cid:
            label = classes.CLASSES[cid].name if cid < classes.N_CLASSES else cid
            problems.append(
                f"instance {iid} ({actor.get('id')}) is listed as {actor.get('class')} but "
                f"{count} of its pixels are labelled {label}"
            )
    for iid, actor in listed.items():
        if actor.get("pixels", 0) != seen.get(iid, 0):
            problems.append(
                f"actor {actor.get('id')} (instance {iid}) lists {actor.get('pixels')} pixels, "
                f"its instance has {seen.get(iid, 0)}"
            )
    return problems


def _read(path: Path) -> np.ndarray | None:
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None


def check_dataset(root: str | Path, on_episode: Callable[[], None] | None = None) -> Report:
    """Every defect found (naming the file) and the dataset's statistics."""
    root = Path(root)
    report = Report()
    try:
        dataset = Dataset(root)
    except (FileNotFoundError, ValueError) as err:
        report.problems.append(str(err))
        return report
    info = dataset.info
    width, height = info.camera["width"], info.camera["height"]
    pixels = {split: np.zeros(256, np.int64) for split in SPLITS}
    for town in dataset.towns:
        folder = root / EPISODES_DIR / town
        if not folder.is_dir():
            report.problems.append(f"{folder}: town {town} has no episodes")
            continue
        for ep in sorted(p for p in folder.iterdir() if not p.name.startswith(".")):
            if not (ep / EPISODE_JSON).is_file():
                report.problems.append(f"{ep}: incomplete episode (no {EPISODE_JSON})")
                continue
            _check_episode(ep, town, info.split_of(town), width, height, report, pixels)
            if on_episode is not None:
                on_episode()
    for town in (
        (p.name for p in (root / EPISODES_DIR).iterdir() if p.is_dir())
        if (root / EPISODES_DIR).is_dir()
        else []
    ):
        if town not in dataset.towns:
            report.problems.append(f"{root / EPISODES_DIR / town}: town {town} is in no split")
    for split, counts in pixels.items():
        total = counts.sum()
        if total:
            report.class_share[split] = {
                c.name: float(counts[c.id] / total) for c in classes.CLASSES if counts[c.id]
            }
    return report


def _check_episode(
    ep: Path, town: str, split: str, width: int, height: int, report: Report, pixels: dict[str, np.ndarray]
) -> None:
    meta = json.loads((ep / EPISODE_JSON).read_text(encoding="utf-8"))
    n = int(meta.get("n_frames", -1))
    if meta.get("town") != town:
        report.problems.append(f"{ep / EPISODE_JSON}: town is {meta.get('town')!r}, but it lies under {town}")
    if meta.get("split") != split:
        report.problems.append(f"{ep / EPISODE_JSON}: split is {meta.get('split')!r}, info.json says {split}")
    lines = (
        (ep / FRAMES_JSONL).read_text(encoding="utf-8").splitlines() if (ep / FRAMES_JSONL).is_file() else []
    )
    if len(lines) != n:
        report.problems.append(f"{ep / FRAMES_JSONL}: {len(lines)} lines for {n} frames")
    frames_meta = []
    for number, line in enumerate(lines):
        try:
            frames_meta.append(json.loads(line))
        except json.JSONDecodeError as err:
            report.problems.append(f"{ep / FRAMES_JSONL}: line {number + 1} is not JSON: {err}")
            frames_meta.append({})
            continue
        if frames_meta[-1].get("index", number) != number:
            report.problems.append(
                f"{ep / FRAMES_JSONL}: line {number + 1} is frame {frames_meta[-1].get('index')!r}, "
                f"expected {number} (a gap or a repeat)"
            )
    has_instances = int(meta.get("format_version", 1)) >= 2
    drive = drive_summary(frames_meta)
    report.episodes += 1
    report.episodes_turn_or_red_stop += drive["turned"] or drive["red_stop"]
    report.episodes_moving_at_start += drive["moving_at_start"]
    for m in frames_meta:
        report.near_vehicle_frames[split] = report.near_vehicle_frames.get(split, 0) + near_vehicle(m)
        for a in m.get("actors", []):
            if a.get("class") == "Vehicles":
                vtype = a.get("type", "?")
                report.vehicle_types[vtype] = report.vehicle_types.get(vtype, 0) + 1
    kind = meta.get("weather", {}).get("kind", "?")
    kind = kind if kind == "dynamic" else meta.get("weather", {}).get("preset", kind)
    report.weather[kind] = report.weather.get(kind, 0) + 1
    good = 0
    for index in range(max(n, 0)):
        name = FRAME_PNG.format(index=index)
        rgb, labels, depth = (_read(ep / d / name) for d in (RGB_DIR, LABELS_DIR, DEPTH_DIR))
        missing = [d for d, img in ((RGB_DIR, rgb), (LABELS_DIR, labels), (DEPTH_DIR, depth)) if img is None]
        if missing:
            report.problems.extend(f"{ep / d / name}: missing or unreadable" for d in missing)
            continue
        if rgb.shape != (height, width, 3):
            report.problems.append(
                f"{ep / RGB_DIR / name}: shape {rgb.shape}, expected ({height}, {width}, 3)"
            )
        if labels.shape != (height, width) or labels.dtype != np.uint8:
            report.problems.append(
                f"{ep / LABELS_DIR / name}: {labels.dtype} {labels.shape}, expected uint8 ({height}, {width})"
            )
            continue
        if labels.max() >= classes.N_CLASSES:
            bad = sorted(set(np.unique(labels[labels >= classes.N_CLASSES]).tolist()))
            report.problems.append(
                f"{ep / LABELS_DIR / name}: label id(s) {bad} outside the {classes.N_CLASSES}-class table"
            )
        if depth.shape != (height, width) or depth.dtype != np.uint16:
            report.problems.append(f"{ep / DEPTH_DIR / name}: {depth.dtype} {depth.shape}, expected uint16")
        elif not np.array_equal(labels == classes.ID["Sky"], depth == 0):
            report.problems.append(f"{ep / LABELS_DIR / name}: Sky and depth 0 disagree")
        cracks = sky_under_ground(labels)
        if cracks:
            report.problems.append(
                f"{ep / LABELS_DIR / name}: {cracks} Sky pixel(s) below the ground (a crack in the world)"
            )
        if has_instances:
            instances = _read(ep / INSTANCES_DIR / name)
            if instances is None:
                report.problems.append(f"{ep / INSTANCES_DIR / name}: missing or unreadable")
            elif instances.shape != (height, width) or instances.dtype != np.uint16:
                report.problems.append(
                    f"{ep / INSTANCES_DIR / name}: {instances.dtype} {instances.shape}, expected uint16"
                )
            else:
                actors = frames_meta[index].get("actors", []) if index < len(frames_meta) else []
                report.problems.extend(
                    f"{ep / INSTANCES_DIR / name}: {p}" for p in verify_instances(labels, instances, actors)
                )
        pixels[split] += np.bincount(labels.ravel(), minlength=256)
        good += 1
    extra = sorted(p.name for p in (ep / RGB_DIR).glob("*.png"))[n:] if (ep / RGB_DIR).is_dir() else []
    if extra:
        report.problems.append(f"{ep / RGB_DIR}: {len(extra)} frame(s) beyond n_frames={n}, e.g. {extra[0]}")
    report.frames[split] = report.frames.get(split, 0) + good
    report.frames_per_town[town] = report.frames_per_town.get(town, 0) + good


def format_report(report: Report) -> str:
    lines = []
    lines.append("frames per split: " + ", ".join(f"{s} {report.frames.get(s, 0)}" for s in SPLITS))
    lines.append(
        "frames per town:  " + ", ".join(f"{t} {n}" for t, n in sorted(report.frames_per_town.items()))
    )
    lines.append("episodes by weather: " + ", ".join(f"{k} {v}" for k, v in sorted(report.weather.items())))
    for split, share in report.class_share.items():
        top = sorted(share.items(), key=lambda kv: -kv[1])
        lines.append(f"class pixels ({split}): " + ", ".join(f"{k} {100 * v:.2f}%" for k, v in top))
    if "train" in report.class_share:
        held = set(report.class_share["train"])
        gaps = [
            f"{split} lacks {', '.join(sorted(held - set(share)))}"
            for split, share in report.class_share.items()
            if split != "train" and held - set(share)
        ]
        lines.append(
            f"classes of train ({len(held)}) in every split: "
            + ("yes" if not gaps else "no, " + "; ".join(gaps))
        )
    if report.frames:
        lines.append(
            f"frames with a vehicle within {NEAR_VEHICLE_M:.0f} m: "
            + ", ".join(
                f"{s} {100 * report.near_vehicle_frames.get(s, 0) / max(report.frames.get(s, 0), 1):.0f}%"
                for s in SPLITS
                if report.frames.get(s)
            )
        )
    if report.episodes:
        lines.append(
            f"episodes: {report.episodes}; with a turn (> {TURN_DEG:.0f} deg) or a stop at a red light "
            f"{100 * report.episodes_turn_or_red_stop / report.episodes:.0f}%; ego faster than "
            f"{MOVING_MPS:.0f} m/s at frame 0 {100 * report.episodes_moving_at_start / report.episodes:.0f}%"
        )
    if report.vehicle_types:
        lines.append(
            "vehicle types (actor-frames): "
            + ", ".join(f"{k} {v}" for k, v in sorted(report.vehicle_types.items(), key=lambda kv: -kv[1]))
        )
    if report.problems:
        lines.append(f"{len(report.problems)} problem(s):")
        lines.extend(f"  {p}" for p in report.problems[:50])
        if len(report.problems) > 50:
            lines.append(f"  ... and {len(report.problems) - 50} more")
    else:
        lines.append("ok: no problems found")
    return "\n".join(lines)


def summary(report: Report) -> dict[str, Any]:
    return {
        "ok": report.ok,
        "frames": report.frames,
        "frames_per_town": report.frames_per_town,
        "weather": report.weather,
        "near_vehicle_frames": report.near_vehicle_frames,
        "vehicle_types": report.vehicle_types,
        "episodes": report.episodes,
        "episodes_turn_or_red_stop": report.episodes_turn_or_red_stop,
        "episodes_moving_at_start": report.episodes_moving_at_start,
        "problems": len(report.problems),
    }
