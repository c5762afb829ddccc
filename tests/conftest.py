"""Shared fixtures: towns built once per test session, and the small builders that several
test modules use (a synthetic dataset, one-step runs, a car, a snapshot, a view down a lane)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from driveguard.segment import SegConfig, train_seg
from driveguard.train import TrainConfig, train
from simdata.dataset import DatasetInfo, EpisodeWriter, write_info
from simdata.snapshot import Snapshot, VehicleState
from simdata.town.build import build_towns, plan_towns
from simdata.town.network import read_network


@pytest.fixture(scope="session")
def towns_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The five styles, town01..town05, built with seed 0."""
    out = tmp_path_factory.mktemp("towns")
    build_towns(plan_towns(5, seed=0), out, workers=2)
    return out


def _write_synthetic(root: Path, splits: dict[str, list[str]], frames: int = 6) -> Path:
    """A tiny dataset of moving gradients, 64x32, written with the dataset writer."""
    for t, town in enumerate(t for towns in splits.values() for t in towns):
        with EpisodeWriter(root / "episodes" / town / "ep000") as writer:
            for i in range(frames):
                y, x = np.mgrid[0:32, 0:64].astype(np.float32)
                rgb = np.stack([(x + 3 * i) % 64 / 64, y / 32, np.full_like(x, 0.3 + 0.1 * t)], axis=2)
                writer.add_frame(
                    (rgb * 255).astype(np.uint8),
                    np.full((32, 64), 7, np.uint8),
                    np.full((32, 64), 10.0),
                    {"sim_time_s": 0.1 * i},
                    instances=np.zeros((32, 64), np.uint16),
                )
            split = next(s for s, towns in splits.items() if town in towns)
            writer.finish({"town": town, "split": split})
    write_info(
        root,
        DatasetInfo(
            format_version=2,
            generator_version="test",
            config={},
            classes=[],
            camera={"width": 64, "height": 32},
            fps=10.0,
            splits=splits,
        ),
    )
    return root


def _make_tiny_runs(root: Path) -> Path:
    """The tiny dataset in root/ds, an STAE run in root/stae and a segmentation run in
    root/seg, each one step long: what tests need to open checkpoints. Returns the dataset."""
    data = _write_synthetic(root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]})
    common = dict(data=str(data), max_steps=1, batch_size=2, crop=(64, 32), device="cpu")
    train(TrainConfig(out=str(root / "stae"), model="stae", val_frames=1, **common), progress=False)
    train_seg(SegConfig(out=str(root / "seg"), val_frames=1, **common), progress=False)
    return data


def _straight_lane(towns_dir, min_length=40.0):
    """A camera pose at the start of a long straight driving lane, looking along it."""
    net = read_network(towns_dir / "town05" / "net.net.xml")
    for lane in sorted(net.driving_lanes(), key=lambda ln: -ln.length_m):
        a, b = lane.shape[0], lane.shape[1]
        if math.dist(a, b) >= min_length:
            yaw = math.atan2(b[1] - a[1], b[0] - a[0])
            return (float(a[0]), float(a[1]), yaw)
    raise AssertionError("no straight lane")


def _car(x, y, yaw, vid="car.test"):
    return VehicleState(
        id=vid,
        type="passenger",
        vclass="passenger",
        center=(x, y, 0.75),
        yaw_rad=yaw,
        length_m=4.6,
        width_m=1.8,
        height_m=1.5,
        speed_mps=0.0,
        signals=0,
    )


def _snap(vehicles=(), persons=(), lights=None):
    return Snapshot(
        time_s=0.0, vehicles=tuple(vehicles), persons=tuple(persons), lights=lights or {}, ego=None
    )


@pytest.fixture(scope="session")
def synthetic_dataset():
    """synthetic_dataset(root, splits, frames=6): a tiny dataset of moving gradients, 64x32."""
    return _write_synthetic


@pytest.fixture(scope="session")
def tiny_runs():
    """tiny_runs(root): the tiny dataset in root/ds, and one-step STAE and segmentation runs in
    root/stae and root/seg; returns the dataset."""
    return _make_tiny_runs


@pytest.fixture(scope="session")
def lane_view(towns_dir) -> tuple[float, float, float]:
    """(x, y, yaw) at the start of town05's longest straight driving lane, looking along it."""
    return _straight_lane(towns_dir)


@pytest.fixture(scope="session")
def car():
    """car(x, y, yaw, vid="car.test"): a standing passenger car there."""
    return _car


@pytest.fixture(scope="session")
def snap():
    """snap(vehicles=(), persons=(), lights=None): a snapshot at t = 0 with no ego."""
    return _snap
