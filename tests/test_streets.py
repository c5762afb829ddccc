"""Streets full of traffic: two-wheelers with riders, an ego that is moving at frame 0, and
what simdata check says about the driving."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from simdata.dataset import FRAMES_JSONL
from simdata.dataset.check import drive_summary, near_vehicle
from simdata.dataset.record import RecordConfig, record_episode
from simdata.town.build import VTYPES
from simdata.world import actors

KIND_SIZES = {
    kind: tuple(float(VTYPES[kind][a]) for a in ("length", "width", "height"))
    for kind in actors.VEHICLE_KINDS
}


@pytest.mark.parametrize("kind", actors.VEHICLE_KINDS)
def test_every_vehicle_kind_fits_its_box(kind):
    size = KIND_SIZES[kind]
    parts = actors.vehicle_shape(kind, *size)
    low, high = actors.bounds(parts)
    half = np.array(size) / 2.0
    assert (low >= -half - 1e-6).all() and (high <= half + 1e-6).all()
    if kind in actors.TWO_WHEELERS:  # a rider sits on it: part of the vehicle, as in CARLA
        assert not parts["rider"].empty and not parts["skin"].empty
        assert high[2] > half[2] - 0.15  # the rider's head is near the top of the box


@pytest.mark.parametrize("kind", actors.VEHICLE_KINDS)
def test_wheels_are_closed_so_no_road_shows_through_them(kind):
    # a face is culled from behind: an open tyre end shows what lies beyond the wheel, in
    # colour and in the labels
    tyres = actors.vehicle_shape(kind, *KIND_SIZES[kind])["rubber"].arrays()
    mesh = trimesh.Trimesh(tyres["positions"], tyres["faces"], process=True)
    assert mesh.is_watertight


@pytest.mark.parametrize("kind", ["bus", "truck"])
def test_buses_and_trucks_have_glass_wheels_under_arches_and_lamps(kind):
    parts = actors.vehicle_shape(kind, *KIND_SIZES[kind])
    for name in ("glass", "rubber", "headlight", "taillight"):
        assert not parts[name].empty, name
    body = parts["body"].arrays()["positions"]
    length, _, height = KIND_SIZES[kind]
    # more than a box: the side profile is cut over the wheels (arch vertices between the
    # sill and the wheel tops)
    low = body[body[:, 2] < -height / 2.0 + 1.1]
    assert len(np.unique(np.round(low[:, 0], 2))) > 6
    # the front wheels sit under the body, inside the box's ends
    rubber = parts["rubber"].arrays()["positions"]  # the tyres, and the truck's bumper and chassis
    wheel_x = rubber[rubber[:, 2] < -height / 2.0 + 0.3, 0]
    assert wheel_x.max() < length / 2.0 - 0.5 and wheel_x.min() > -length / 2.0 + 0.5


def _meta(yaws, speeds, light=None, actors_=()):
    return [
        {
            "ego": {"center": [0.0, 0.0, 0.75], "yaw": y, "speed_mps": v, "next_light": light},
            "actors": list(actors_),
        }
        for y, v in zip(yaws, speeds, strict=True)
    ]


def test_the_drive_summary_finds_turns_red_stops_and_a_moving_start():
    straight = _meta([0.0] * 5, [8.0] * 5)
    assert drive_summary(straight) == {"turned": False, "red_stop": False, "moving_at_start": True}
    turn = _meta(np.linspace(3.0, 3.0 + math.radians(80), 5), [6.0] * 5)  # across the +-pi seam
    turn = [
        {**m, "ego": {**m["ego"], "yaw": (m["ego"]["yaw"] + math.pi) % (2 * math.pi) - math.pi}} for m in turn
    ]
    assert drive_summary(turn)["turned"]
    red = _meta([0.0] * 3, [2.0, 0.2, 0.0], light={"distance_m": 6.0, "state": "r"})
    summary = drive_summary(red)
    assert summary["red_stop"] and not summary["moving_at_start"]
    green = _meta([0.0] * 3, [2.0, 0.2, 0.0], light={"distance_m": 6.0, "state": "G"})
    assert not drive_summary(green)["red_stop"]


def test_a_vehicle_counts_as_near_within_50_m_of_the_ego():
    car = {"class": "Vehicles", "box3d": {"center": [30.0, 40.0, 0.75]}}  # 50 m away
    far = {"class": "Vehicles", "box3d": {"center": [60.0, 0.0, 0.75]}}
    person = {"class": "Pedestrian", "box3d": {"center": [1.0, 0.0, 0.9]}}
    assert near_vehicle(_meta([0.0], [1.0], actors_=[car])[0])
    assert not near_vehicle(_meta([0.0], [1.0], actors_=[far, person])[0])


def test_the_ego_is_moving_at_frame_0_and_actors_name_their_type(towns_dir, tmp_path):
    config = RecordConfig(frames=3, width=128, height=64, weather="ClearNoon", seed=6, warmup_s=40.0)
    episode = record_episode(towns_dir / "town01", tmp_path / "ep", config)
    lines = [json.loads(line) for line in (episode / FRAMES_JSONL).read_text().splitlines()]
    assert lines[0]["ego"]["speed_mps"] > 3.0
    assert "next_light" in lines[0]["ego"]
    kinds = {a["type"] for line in lines for a in line["actors"]}
    assert kinds and kinds <= {*actors.VEHICLE_KINDS, "pedestrian"}


def test_walkers_stride_and_standers_do_not():
    assert actors.stride_of("ped.1", 0.0, 12.3) == 0
    strides = {actors.stride_of("ped.1", 1.3, t / 10.0) for t in range(20)}
    assert strides == {-1, 0, 1}  # a gait cycle of 1.4 m at 1.3 m/s passes all three
    standing, forward = (actors.bounds(actors.person_shape(stride=s)) for s in (0, 1))
    assert standing[1][0] - standing[0][0] < 0.3 < forward[1][0] - forward[0][0]  # legs apart
    assert forward[0][2] == pytest.approx(0.0, abs=1e-6)  # feet stay on the ground


def test_one_draw_per_shape_and_each_vehicle_wears_its_own_paint(car, lane_view, snap, towns_dir):
    import dataclasses

    from simdata.camera import Camera
    from simdata.render.renderer import Renderer, paint_code
    from simdata.render.weather import lighting, preset
    from simdata.world.kinds import load_world

    assert paint_code((1.0, 0.0, 0.0)) == 1 + 0xFF0000 and paint_code((0.0, 0.0, 0.0)) == 1.0
    world, atlas, _ = load_world(towns_dir / "town05")
    camera = Camera(256, 128)
    x, y, yaw = lane_view
    f, left = (math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))
    ids = next(
        (a, b)
        for a in (f"car{i}" for i in range(50))
        for b in (f"car{j}" for j in range(50, 100))
        if actors.PAINTS[actors.paint_index(a)][0] > 0.5 > actors.PAINTS[actors.paint_index(b)][0]
    )  # a light and a dark paint
    cars = [
        dataclasses.replace(
            car(x + 12 * f[0] + s * 1.3 * left[0], y + 12 * f[1] + s * 1.3 * left[1], yaw), id=i
        )
        for s, i in zip((-1, 1), ids, strict=True)
    ]
    with Renderer(world, atlas, camera) as renderer:
        frame = renderer.render(snap(cars), camera.pose(x, y, yaw), lighting(preset("ClearNoon")))
        assert len(renderer._vehicle_groups) == 1  # both in one instanced draw
    instance = {a.id: a.instance for a in frame.actors}
    light, dark = (frame.rgb[frame.instances == instance[i]].astype(float).mean() for i in ids)
    assert light > dark + 30


def test_simdata_actors_draws_each_road_user(towns_dir, tmp_path):
    from simdata import classes
    from simdata.cli import main
    from simdata.dataset import read_png
    from simdata.dataset.gallery import ACTOR_LINEUP

    out = tmp_path / "actors.png"
    assert (
        main(["actors", "--town", str(towns_dir / "town05"), "--out", str(out), "--size", "96x64", "-q"]) == 0
    )
    image = read_png(out)
    assert image.shape == (128, 96 * (len(ACTOR_LINEUP) + 1), 3)
    labels = image[64:]  # the colourised labels row
    for k in range(len(ACTOR_LINEUP) + 1):
        view = labels[:, 96 * k : 96 * (k + 1)].reshape(-1, 3)
        cls = "Pedestrian" if k == len(ACTOR_LINEUP) else "Vehicles"
        assert (view == classes.PALETTE[classes.ID[cls]]).all(axis=1).sum() > 20, (k, cls)


def test_check_names_the_classes_a_split_lacks():
    from simdata.dataset.check import Report, format_report

    report = Report(
        class_share={
            "train": {"Road": 0.5, "Vegetation": 0.3, "Vehicles": 0.2},
            "val": {"Road": 0.6, "Vegetation": 0.2, "Vehicles": 0.2},
            "test": {"Road": 0.9, "Vehicles": 0.1},
        }
    )
    assert "classes of train (3) in every split: no, test lacks Vegetation" in format_report(report)
    report.class_share["test"]["Vegetation"] = 1e-6
    assert "classes of train (3) in every split: yes" in format_report(report)
