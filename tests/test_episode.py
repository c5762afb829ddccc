"""Recording episodes: the on-disk format, determinism, class coverage and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from simdata import classes
from simdata.cli import main
from simdata.dataset import EPISODE_JSON, FRAMES_JSONL, EpisodeWriter, depth_from_png, read_png
from simdata.dataset.record import RecordConfig, record_episode
from simdata.world.kinds import load_world


@pytest.fixture(scope="module")
def world05(towns_dir):
    return load_world(towns_dir / "town05")


def _files(folder):
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_an_episode_has_the_format_and_same_seed_same_bytes(towns_dir, world05, tmp_path):
    config = RecordConfig(frames=3, width=64, height=32, weather="dynamic", seed=4, warmup_s=20.0)
    a = record_episode(towns_dir / "town05", tmp_path / "a", config, world=world05)
    b = record_episode(towns_dir / "town05", tmp_path / "b", config, world=world05)
    assert _files(a) == _files(b)
    info = json.loads((a / EPISODE_JSON).read_text())
    assert info["n_frames"] == 3 and info["town"] == "town05" and info["fps"] == 10.0
    assert info["weather"]["kind"] == "dynamic" and info["camera"]["width"] == 64
    lines = [json.loads(line) for line in (a / FRAMES_JSONL).read_text().splitlines()]
    assert [line["index"] for line in lines] == [0, 1, 2]
    assert lines[1]["sim_time_s"] == pytest.approx(lines[0]["sim_time_s"] + 0.1)
    assert set(lines[0]) >= {"ego", "camera_pose", "weather", "actors", "sim_time_s"}
    rgb = read_png(a / "rgb" / "000002.png")
    labels = read_png(a / "labels" / "000002.png")
    depth = depth_from_png(read_png(a / "depth" / "000002.png"))
    assert rgb.shape == (32, 64, 3) and labels.shape == (32, 64) and labels.dtype == np.uint8
    assert np.array_equal(labels == classes.ID["Sky"], depth == 0)
    other = record_episode(
        towns_dir / "town05",
        tmp_path / "c",
        RecordConfig(frames=3, width=64, height=32, seed=5, warmup_s=20.0),
        world=world05,
    )
    assert _files(other) != _files(a)


def test_actors_are_listed_exactly_when_drawn_even_beside_the_camera(
    car, lane_view, snap, towns_dir, world05
):
    import math

    from simdata.camera import Camera
    from simdata.dataset.record import annotate
    from simdata.render.renderer import Renderer
    from simdata.render.weather import lighting, preset

    world, atlas, _ = world05
    camera = Camera(128, 64)
    x, y, yaw = lane_view
    f, left = (math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))
    seen = car(x + 15 * f[0], y + 15 * f[1], yaw, vid="seen")
    hidden = car(x + 30 * f[0], y + 30 * f[1], yaw, vid="hidden")  # right behind `seen`
    behind = car(x - 15 * f[0], y - 15 * f[1], yaw, vid="behind")
    # level with the camera, one lane to the left: half of it is behind the near plane
    beside = car(x + 0.5 * f[0] + 2.6 * left[0], y + 0.5 * f[1] + 2.6 * left[1], yaw, vid="beside")
    pose = camera.pose(x, y, yaw)
    snap = snap([seen, hidden, behind, beside])
    with Renderer(world, atlas, camera) as renderer:
        frame = renderer.render(snap, pose, lighting(preset("ClearNoon")))
    actors = {a["id"]: a for a in annotate(frame, camera, pose)}
    assert "seen" in actors and "beside" in actors and "behind" not in actors
    for a in actors.values():
        assert a["pixels"] == int((frame.instances == a["instance"]).sum()) > 0
        assert (frame.labels[frame.instances == a["instance"]] == classes.ID["Vehicles"]).all()
    # every Vehicles pixel belongs to a listed actor
    listed = np.isin(frame.instances, [a["instance"] for a in actors.values()])
    assert np.array_equal(listed, frame.labels == classes.ID["Vehicles"])
    x0, y0, x1, y1 = actors["seen"]["box2d"]
    u, v = camera.project(pose, [seen.center])[0][0]
    assert x0 <= u <= x1 and y0 <= v <= y1 and 0 <= x0 < x1 <= 128 and 0 <= y0 < y1 <= 64
    assert actors["seen"]["box3d"]["size"] == [4.6, 1.8, 1.5]
    # the car beside the camera fills the left edge: its box reaches it, clipped to the image
    x0, y0, x1, y1 = actors["beside"]["box2d"]
    assert x0 == 0 and 0 <= y0 < y1 <= 64 and x1 > 10
    ys, xs = np.nonzero(frame.instances == actors["beside"]["instance"])
    assert x0 <= xs.min() and xs.max() < x1 and y0 <= ys.min() and ys.max() < y1
    assert "hidden" not in actors or actors["hidden"]["pixels"] < actors["seen"]["pixels"]


def test_an_interrupted_episode_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError, match="boom"), EpisodeWriter(tmp_path / "ep") as writer:
        writer.add_frame(
            np.zeros((4, 8, 3), np.uint8),
            np.zeros((4, 8), np.uint8),
            np.zeros((4, 8)),
            {},
            instances=np.zeros((4, 8), np.uint16),
        )
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rerun_keeps_the_complete_episode(tmp_path):
    frame = (np.zeros((4, 8, 3), np.uint8), np.zeros((4, 8), np.uint8), np.ones((4, 8)))
    with EpisodeWriter(tmp_path / "ep") as writer:
        writer.add_frame(*frame, {}, instances=np.zeros((4, 8), np.uint16))
        writer.finish({"town": "town01"})
    before = _files(tmp_path / "ep")
    with pytest.raises(ValueError, match="rgb must be"), EpisodeWriter(tmp_path / "ep") as writer:
        writer.add_frame(np.zeros((4, 8), np.uint8), *frame[1:], {}, instances=np.zeros((4, 8), np.uint16))
    assert _files(tmp_path / "ep") == before
    assert [p.name for p in tmp_path.iterdir()] == ["ep"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--weather", "Sunny"], "unknown weather 'Sunny'"),
        (["--size", "512"], "size must be WxH"),
        (["--size", "16x8"], "too small"),
        (["--fps", "0"], "--fps: must be > 0"),
        (["--fps", "-5"], "--fps: must be > 0"),
    ],
)
def test_bad_record_arguments_are_named(towns_dir, tmp_path, capsys, args, message):
    argv = [
        "record",
        "--town",
        str(towns_dir / "town05"),
        "--out",
        str(tmp_path / "ep"),
        "--frames",
        "2",
        *args,
    ]
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "ep").exists()


def test_a_town_folder_missing_files_is_named(towns_dir, tmp_path, capsys):
    import shutil

    broken = tmp_path / "town05"
    shutil.copytree(towns_dir / "town05", broken)
    (broken / "net.net.xml").unlink()
    assert main(["record", "--town", str(broken), "--out", str(tmp_path / "ep"), "-q"]) == 2
    assert "lacks net.net.xml" in capsys.readouterr().err
    assert main(["record", "--town", str(tmp_path / "nowhere"), "--out", str(tmp_path / "ep"), "-q"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_a_200_frame_episode_shows_at_least_12_of_the_required_classes(towns_dir, tmp_path):
    config = RecordConfig(frames=200, width=256, height=128, seed=1)
    ep = record_episode(towns_dir / "town01", tmp_path / "ep", config)
    counts = np.zeros(256, np.int64)
    for i in range(200):
        counts += np.bincount(read_png(ep / "labels" / f"{i:06d}.png").ravel(), minlength=256)
    present = [name for name in classes.REQUIRED if counts[classes.ID[name]] > 0]
    assert len(present) >= 12, f"missing {set(classes.REQUIRED) - set(present)}"


@pytest.mark.slow
def test_each_style_shows_its_character(towns_dir, tmp_path):
    share = {}
    for number, style in enumerate(("downtown", "radial", "suburb", "boulevard", "oldtown"), start=1):
        config = RecordConfig(frames=40, width=128, height=64, weather="ClearNoon", seed=3)
        ep = record_episode(towns_dir / f"town{number:02d}", tmp_path / style, config)
        counts = np.zeros(256, np.int64)
        for i in range(40):
            counts += np.bincount(read_png(ep / "labels" / f"{i:06d}.png").ravel(), minlength=256)
        share[style] = {c.name: counts[c.id] / counts.sum() for c in classes.CLASSES}
    green = {s: v["Vegetation"] + v["Terrain"] for s, v in share.items()}
    assert share["downtown"]["Building"] > 2 * share["suburb"]["Building"]
    assert green["suburb"] == max(green.values())
    assert share["boulevard"]["Road"] > share["oldtown"]["Road"]


@pytest.mark.parametrize(
    ("kind", "dtype", "shape"),
    [
        ("photo", np.uint8, (32, 64, 3)),
        ("flat", np.uint8, (32, 64)),
        ("flat", np.uint16, (32, 64)),
        ("smooth", np.uint16, (32, 64)),
        (None, np.uint8, (32, 64, 3)),
    ],
)
def test_every_png_kind_reads_back_exactly(kind, dtype, shape, tmp_path):
    from simdata.dataset.format import write_png

    image = np.random.default_rng(0).integers(0, np.iinfo(dtype).max, size=shape, dtype=dtype)
    image[:, : shape[1] // 2] = image[0, 0]  # flat half, noisy half
    write_png(tmp_path / "x.png", image, kind)
    back = read_png(tmp_path / "x.png")
    assert back.dtype == dtype and np.array_equal(back, image)


def test_an_unknown_png_kind_is_named(tmp_path):
    from simdata.dataset.format import write_png

    with pytest.raises(ValueError, match="unknown PNG kind 'jpeg'; valid: photo, flat, smooth"):
        write_png(tmp_path / "x.png", np.zeros((4, 4), np.uint8), "jpeg")
