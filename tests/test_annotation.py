"""Every label pixel accounted for: instance ids against frames.jsonl, watertight ground, and
weather that changes RGB only."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from simdata import classes
from simdata.dataset import FRAMES_JSONL, depth_from_png, read_png
from simdata.dataset.check import sky_under_ground, verify_instances
from simdata.dataset.generate import GenerateConfig, plan_episodes
from simdata.dataset.record import RecordConfig, annotate, record_episode
from simdata.snapshot import SIGNAL_BRAKELIGHT
from simdata.world.kinds import load_world

SKY = classes.ID["Sky"]


def _layers(episode, index):
    name = f"{index:06d}.png"
    return (
        read_png(episode / "labels" / name),
        depth_from_png(read_png(episode / "depth" / name)),
        read_png(episode / "instances" / name),
    )


def test_the_dynamic_share_holds_over_the_dataset_not_per_town():
    config = GenerateConfig(towns=5, episodes_per_town=2, dynamic_fraction=0.8)
    plans = plan_episodes(config, [f"town{i:02d}" for i in range(1, 6)])
    assert sum(p.config.weather == "dynamic" for p in plans) == 8
    # spread over the towns: no town is left without a dynamic episode
    assert {p.town for p in plans if p.config.weather == "dynamic"} == {p.town for p in plans}
    for fraction, expected in ((0.0, 0), (1.0, 10), (0.5, 5), (0.25, 3)):
        towns = ["a", "b", "c", "d", "e"]
        plans = plan_episodes(dataclasses.replace(config, dynamic_fraction=fraction), towns)
        assert sum(p.config.weather == "dynamic" for p in plans) == expected


def test_every_actor_pixel_is_an_annotated_actor_in_all_five_styles(towns_dir, tmp_path):
    """200 frames, 40 in each SUMO style, at the dataset's 512x256."""
    frames = vehicles = people = 0
    for town in ("town01", "town02", "town03", "town04", "town05"):
        # the towns are populated from their first step, so a short warm-up shows full streets
        config = RecordConfig(frames=40, weather="ClearNoon", seed=3, warmup_s=10.0)
        episode = record_episode(towns_dir / town, tmp_path / town, config)
        lines = [json.loads(line) for line in (episode / FRAMES_JSONL).read_text().splitlines()]
        for index, meta in enumerate(lines):
            labels, depth, instances = _layers(episode, index)
            assert verify_instances(labels, instances, meta["actors"]) == [], f"{town} frame {index}"
            assert np.array_equal(labels == SKY, depth == 0), f"{town} frame {index}: sky with depth"
            assert sky_under_ground(labels) == 0, f"{town} frame {index}: a crack shows the sky"
            for actor in meta["actors"]:
                x0, y0, x1, y1 = actor["box2d"]
                assert 0 <= x0 < x1 <= 512 and 0 <= y0 < y1 <= 256
                ys, xs = np.nonzero(instances == actor["instance"])
                assert x0 <= xs.min() and xs.max() < x1 and y0 <= ys.min() and ys.max() < y1
            frames += 1
            vehicles += sum(a["class"] == "Vehicles" for a in meta["actors"])
            people += sum(a["class"] == "Pedestrian" for a in meta["actors"])
    assert frames == 200 and vehicles > 0 and people > 0


def test_the_sky_check_finds_a_crack():
    labels = np.full((6, 4), classes.ID["Building"], np.uint8)
    labels[:2] = SKY
    labels[3:] = classes.ID["Road"]
    assert sky_under_ground(labels) == 0
    labels[4, 1] = SKY  # a one-pixel hole in the road
    assert sky_under_ground(labels) == 1


def test_people_stand_on_the_sidewalk_and_their_box_fits_the_body(towns_dir):
    from simdata.world import actors

    world, _, _ = load_world(towns_dir / "town01")
    point = world.raised.representative_point()
    assert world.ground_z(np.array([[point.x, point.y]]))[0] == pytest.approx(0.15)
    low, high = actors.bounds(actors.person_shape())
    assert low[2] == 0.0 and high[2] == pytest.approx(1.75, abs=0.02)
    assert high[0] - low[0] < 0.3  # a body is about 0.24 m deep, not 0.5


@pytest.fixture
def braking_scene(car, lane_view, snap, towns_dir):
    """town05's world, a 256x128 camera down a lane, and two cars ahead, the near one braking."""
    from simdata.camera import Camera

    world, atlas, _ = load_world(towns_dir / "town05")
    camera = Camera(256, 128)
    x, y, yaw = lane_view
    f = (math.cos(yaw), math.sin(yaw))
    cars = [
        dataclasses.replace(
            car(x + d * f[0], y + d * f[1], yaw, vid=f"car{d}"), signals=SIGNAL_BRAKELIGHT if d == 8 else 0
        )
        for d in (8, 20)
    ]
    return world, atlas, camera, snap(cars), camera.pose(x, y, yaw)


def test_lights_and_weather_change_rgb_only_in_the_renderer(braking_scene):
    from simdata.render.renderer import Renderer
    from simdata.render.weather import PRESETS, lighting, preset

    world, atlas, camera, snap, pose = braking_scene
    out = {}
    with Renderer(world, atlas, camera) as renderer:
        for name in PRESETS:  # all 18
            out[name] = renderer.render(snap, pose, lighting(preset(name)))
    noon = out["ClearNoon"]
    assert annotate(noon, camera, pose)[0]["id"] == "car8"
    for name, frame in out.items():
        assert np.array_equal(frame.labels, noon.labels), name
        assert np.array_equal(frame.depth, noon.depth), name
        assert np.array_equal(frame.instances, noon.instances), name
        assert annotate(frame, camera, pose) == annotate(noon, camera, pose), name
    assert not np.array_equal(out["ClearNight"].rgb, noon.rgb)
    # the braking car's tail lamps glow red by day: its reddest pixels are far redder than
    # those of the same car without brakes
    with Renderer(world, atlas, camera) as renderer:
        plain = renderer.render(
            dataclasses.replace(
                snap, vehicles=tuple(dataclasses.replace(v, signals=0) for v in snap.vehicles)
            ),
            pose,
            lighting(preset("ClearNoon")),
        )
    mask = noon.instances == 1
    redness = lambda frame: (frame.rgb[..., 0].astype(int) - frame.rgb[..., 1])[mask].max()  # noqa: E731
    assert redness(noon) > redness(plain) + 60
    assert np.array_equal(plain.labels, noon.labels) and np.array_equal(plain.depth, noon.depth)


def test_recorded_weather_presets_differ_in_rgb_and_weather_only(towns_dir, tmp_path):
    episodes = {}
    world = load_world(towns_dir / "town01")  # built once: the static world does not depend on the weather
    for name in ("ClearNoon", "ClearNight", "HardRainNight", "FogSunset", "dynamic"):
        config = RecordConfig(frames=12, width=256, height=128, weather=name, seed=2, warmup_s=10.0)
        episodes[name] = record_episode(towns_dir / "town01", tmp_path / name, config, world=world)

    def content(episode):
        lines = [json.loads(line) for line in (episode / FRAMES_JSONL).read_text().splitlines()]
        for line in lines:
            line.pop("weather")
        files = {
            p.relative_to(episode).as_posix(): p.read_bytes()
            for layer in ("labels", "depth", "instances")
            for p in sorted((episode / layer).glob("*.png"))
        }
        return lines, files

    noon_lines, noon_files = content(episodes["ClearNoon"])
    assert len(noon_files) == 36 and any(line["actors"] for line in noon_lines)
    for name, episode in episodes.items():
        lines, files = content(episode)
        assert lines == noon_lines, name
        assert files == noon_files, name
    night = read_png(episodes["ClearNight"] / "rgb" / "000005.png")
    assert not np.array_equal(night, read_png(episodes["ClearNoon"] / "rgb" / "000005.png"))


def _staircase(slope: float, n: int = 48, ss: int = 8):
    """A hard-edged slanted edge as an aliased renderer draws it, and its true coverage."""
    centre = np.arange(n) + 0.5
    hard = (centre[:, None] > slope * centre[None, :] + 9.3).astype(float)
    fine = (np.arange(n * ss) + 0.5) / ss
    exact = (fine[:, None] > slope * fine[None, :] + 9.3).reshape(n, ss, n, ss).mean(axis=(1, 3))
    to_rgb = lambda a: np.repeat(a[..., None] * 200 + 30, 3, axis=2)  # noqa: E731
    return to_rgb(hard).astype(np.uint8), to_rgb(exact)


@pytest.mark.parametrize("slope", [0.15, 0.5, 1.0, 3.0])
def test_fxaa_brings_a_jagged_edge_closer_to_its_coverage(slope):
    from simdata.render.antialias import fxaa

    hard, exact = _staircase(slope)
    smoothed = fxaa(hard)
    assert np.abs(smoothed - exact).mean() < 0.8 * np.abs(hard - exact).mean()
    flat = np.full((16, 16, 3), 90, np.uint8)
    assert np.array_equal(fxaa(flat), flat)  # nothing to do without an edge
    # limited to where the geometry has edges, it leaves everything else alone
    assert np.array_equal(fxaa(hard, np.zeros(hard.shape[:2], bool)), hard)


def test_antialiasing_changes_rgb_only(braking_scene):
    from simdata.render.renderer import Renderer
    from simdata.render.weather import lighting, preset

    world, atlas, camera, snap, pose = braking_scene
    frames = {}
    for mode in ("none", "fxaa", "msaa"):
        with Renderer(world, atlas, camera, antialias=mode) as renderer:
            frames[mode] = renderer.render(snap, pose, lighting(preset("ClearNoon")))
    for mode in ("fxaa", "msaa"):
        for layer in ("labels", "depth", "instances"):
            assert np.array_equal(getattr(frames[mode], layer), getattr(frames["none"], layer)), (mode, layer)
        assert not np.array_equal(frames[mode].rgb, frames["none"].rgb), mode
    with pytest.raises(ValueError, match="antialias must be one of fxaa, msaa, none, got 'ssaa'"):
        RecordConfig(antialias="ssaa")
