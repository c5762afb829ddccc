"""highway-env scenes in the 3D world: mirrored lanes, exact labels, vehicles where highway-env has them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simdata import classes
from simdata.camera import Camera
from simdata.dataset import read_png
from simdata.dataset.record import RecordConfig, record_episode
from simdata.render.weather import lighting, preset
from simdata.town import highway
from simdata.town.build import build_towns, plan_towns
from simdata.town.recipe import get_style
from simdata.world.kinds import load_world
from simdata.world.materials import build_atlas, build_materials
from simdata.world.motorway import build_highway_world


@pytest.fixture(scope="module")
def motorway():
    """A short 3-lane highway-v0 with light traffic, its lanes and a snapshot of its vehicles."""
    env = highway.make_env("highway", {"lanes_count": 3, "vehicles_count": 12})
    env.reset(seed=4)
    lanes = highway.road_lanes(env.unwrapped.road, max_length_m=900.0)
    snap = highway.snapshot(env, highway.VehicleIds(), 0.0)
    env.close()
    return lanes, snap


def test_the_mirror_keeps_traffic_on_the_right(motorway):
    lanes, snap = motorway
    # highway-env numbers lanes from its left; mirrored, lane 0 is the northernmost of
    # traffic driving east, so each higher index lies to the drivers' right (south)
    by_index = sorted(lanes, key=lambda lane: lane.key[2])
    ys = [lane.centre[0, 1] for lane in by_index]
    assert ys == sorted(ys, reverse=True) and ys[0] - ys[1] == pytest.approx(4.0)
    for lane in lanes:
        direction = lane.centre[-1] - lane.centre[0]
        to_right = lane.right[0] - lane.centre[0]
        assert direction[0] * to_right[1] - direction[1] * to_right[0] < 0  # right of the heading
    assert by_index[0].left_line == "continuous" and by_index[-1].right_line == "continuous"
    for v in snap.vehicles:
        assert abs(math.remainder(v.yaw_rad, 2 * math.pi)) < 0.3  # everyone drives east
        assert min(ys) - 2.5 < v.center[1] < max(ys) + 2.5  # on the carriageway


def test_lanes_round_trip_through_lanes_json(motorway, tmp_path):
    lanes, _ = motorway
    highway.write_lanes(tmp_path / "lanes.json", lanes)
    again = highway.read_lanes(tmp_path / "lanes.json")
    assert [lane.id for lane in again] == [lane.id for lane in lanes]
    np.testing.assert_allclose(again[1].right, lanes[1].right, atol=0.006)
    assert again[2].left_line == lanes[2].left_line


def test_the_highway_renders_with_exact_classes_and_vehicles_on_their_pixels(motorway):
    from simdata.render.renderer import Renderer

    lanes, snap = motorway
    recipe = get_style("motorway")
    world = build_highway_world(lanes, recipe, seed=1)
    camera = Camera(256, 128)
    ego = snap.ego
    pose = camera.pose(ego.center[0], ego.center[1], ego.yaw_rad)
    with Renderer(world, build_atlas(build_materials(recipe, seed=1)), camera) as renderer:
        frame = renderer.render(snap, pose, lighting(preset("ClearNoon")), seed=0)
    present = {classes.CLASSES[i].name for i in np.unique(frame.labels)}
    assert {"Road", "RoadLine", "Vehicles", "Terrain", "Sky", "GuardRail"} <= present
    checked = 0
    for v in snap.vehicles:
        if v.id == ego.id or math.dist(v.center[:2], ego.center[:2]) > 80.0:
            continue
        (u, w), z = (a[0] for a in camera.project(pose, np.array([v.center])))
        if z <= 1.0 or not (0 <= u < camera.width and 0 <= w < camera.height):
            continue
        assert frame.labels[int(w), int(u)] == classes.ID["Vehicles"], v
        checked += 1
    assert checked >= 2


def test_unknown_scenarios_and_config_keys_are_refused():
    with pytest.raises(
        ValueError, match="unknown highway-env scenario 'autobahn'; valid: highway, highway-fast, merge"
    ):
        highway.make_env("autobahn")
    with pytest.raises(ValueError, match=r"no config key\(s\) \['lanes'\]"):
        highway.make_env("highway", {"lanes": 3})


@pytest.fixture(scope="module")
def roundabout_town(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    specs = plan_towns(1, seed=0, styles=["roundabout"])
    build_towns(specs, root / "towns")
    return root / "towns" / specs[0].id


def test_both_kinds_of_town_go_through_one_protocol(roundabout_town, towns_dir, tmp_path):
    from simdata.town.info import HIGHWAY_ENV, SUMO, read_town
    from simdata.world.kinds import KINDS, check_town, kind_of

    for folder, name in ((towns_dir / "town03", SUMO), (roundabout_town, HIGHWAY_ENV)):
        info = read_town(folder)
        kind = kind_of(info)
        assert kind is KINDS[name] and info.kind == name
        assert all((folder / f).is_file() for f in kind.files(info))
        roads, _, _ = kind.roads(folder)
        assert len(roads) > 4 and all(len(centre) >= 2 and width > 2.0 for centre, width in roads)
    # a kind builds what it names: the roundabout again, in a fresh folder
    spec = plan_towns(1, seed=0, styles=["roundabout"])[0]
    (tmp_path / "again").mkdir()
    again = KINDS[HIGHWAY_ENV].build(spec, tmp_path / "again")
    assert again == read_town(roundabout_town)
    # and a folder missing one of its kind's files is named
    (tmp_path / "again" / highway.LANES_FILE).unlink()
    with pytest.raises(FileNotFoundError, match="lacks lanes.json"):
        check_town(tmp_path / "again")


def test_a_roundabout_town_records_episodes_in_the_dataset_format(roundabout_town, tmp_path):
    import json

    town = roundabout_town
    assert (town / highway.LANES_FILE).is_file() and not (town / "net.net.xml").exists()
    world = load_world(town)
    assert world[2].highway_env["env_id"] == "roundabout-v1" and world[0].triangle_count() > 1000
    out = tmp_path / "episodes" / town.name / "ep000"
    config = RecordConfig(frames=3, width=128, height=64, weather="ClearNoon", warmup_s=1.0)
    record_episode(town, out, config, world=world)
    meta = json.loads((out / "episode.json").read_text())
    assert meta["style"] == "roundabout" and meta["n_frames"] == 3
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    # the ego moves through highway-env's traffic and sees its vehicles as actors
    assert frames[0]["ego"]["center"] != frames[-1]["ego"]["center"]
    labels = read_png(out / "labels" / "000000.png")
    assert {classes.ID["Road"], classes.ID["Terrain"], classes.ID["Sky"]} <= set(np.unique(labels).tolist())


def test_bench_and_gallery_run_on_a_highway_town(roundabout_town, tmp_path):
    from simdata.bench import run_bench
    from simdata.dataset.gallery import render_gallery

    result = run_bench(size=(64, 32), frames=2, town_dir=roundabout_town, warmup_frames=0)
    assert result["town"] == "roundabout" and result["fps_sim_render"] > 0
    (path,) = render_gallery(roundabout_town, tmp_path, size=(64, 32), presets=["ClearNoon"])
    assert read_png(path).shape == (32, 64 * 3, 3)  # RGB | labels | depth
