"""The renderer: exact labels, depth, occlusion, and weather that changes only the colours."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simdata import classes
from simdata.camera import Camera
from simdata.render.compat import RenderError, select_platform
from simdata.render.renderer import Renderer
from simdata.render.weather import lighting, preset
from simdata.snapshot import PersonState
from simdata.world.kinds import load_world

SKY = classes.ID["Sky"]


@pytest.fixture(scope="module")
def scene(towns_dir):
    """town05's world and a small renderer on it."""
    world, atlas, _ = load_world(towns_dir / "town05")
    camera = Camera(160, 80)
    renderer = Renderer(world, atlas, camera)
    yield world, camera, renderer
    renderer.close()


def test_platform_is_chosen_and_unknown_platform_is_named(monkeypatch):
    assert select_platform() in ("egl", "osmesa")
    monkeypatch.setenv("PYOPENGL_PLATFORM", "directx")
    with pytest.raises(RenderError, match="'directx' is not supported"):
        select_platform()


def test_no_working_platform_says_what_to_install(monkeypatch):
    import simdata.render.compat as render

    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(render, "_probe", lambda platform: False)
    with pytest.raises(RenderError, match="libosmesa6"):
        select_platform()


def test_another_pyrender_version_is_refused_before_any_patch(monkeypatch, scene):
    import pyrender

    import simdata.render.compat as compat

    monkeypatch.setattr(compat, "_PYRENDER", None)  # as in a fresh process
    monkeypatch.setattr(pyrender, "__version__", "0.2.0")
    draw = pyrender.Scene.add_node
    with pytest.raises(RenderError, match=r"pyrender 0\.2\.0 .* written for 0\.1\.45.*make setup"):
        compat.load(max_point_lights=6, shadow_texels=1024)
    assert pyrender.Scene.add_node is draw  # nothing was patched twice


def test_labels_are_table_ids_and_sky_is_exactly_depth_zero(lane_view, snap, scene, towns_dir):
    world, camera, renderer = scene
    x, y, yaw = lane_view
    frame = renderer.render(snap(), camera.pose(x, y, yaw), lighting(preset("ClearNoon")))
    assert frame.rgb.shape == (80, 160, 3) and frame.rgb.dtype == np.uint8
    assert frame.labels.dtype == np.uint8 and frame.labels.max() < classes.N_CLASSES
    assert set(np.unique(frame.labels)) <= {c.id for c in classes.CLASSES}
    assert np.array_equal(frame.labels == SKY, frame.depth == 0)
    assert {classes.ID["Road"], classes.ID["Sky"]} <= set(np.unique(frame.labels))


def test_vehicle_and_pedestrian_centres_land_on_their_classes(car, lane_view, snap, scene, towns_dir):
    world, camera, renderer = scene
    x, y, yaw = lane_view
    f = np.array([math.cos(yaw), math.sin(yaw)])
    car = car(x + 14 * f[0], y + 14 * f[1], yaw)
    person = PersonState(
        id="ped.test",
        position=(x + 7 * f[0] - 1.2 * f[1], y + 7 * f[1] + 1.2 * f[0]),
        yaw_rad=yaw + math.pi / 2,
        speed_mps=0.0,
    )
    pose = camera.pose(x, y, yaw)
    frame = renderer.render(snap([car], [person]), pose, lighting(preset("ClearNoon")))
    for centre, name in ((car.center, "Vehicles"), ((*person.position, 0.95), "Pedestrian")):
        uv, depth = camera.project(pose, np.array([centre]))
        u, v = int(uv[0, 0]), int(uv[0, 1])
        assert frame.labels[v, u] == classes.ID[name], name
        assert frame.depth[v, u] < depth[0] + 1.0


def test_a_building_in_front_hides_a_car_in_labels_and_depth(car, snap, scene, towns_dir):
    world, camera, renderer = scene
    from simdata.town.network import read_network

    net = read_network(towns_dir / "town05" / "net.net.xml")
    lane_points = np.concatenate([ln.shape for ln in net.driving_lanes()])
    building = max(world.buildings, key=lambda b: b.area)
    c = np.array(building.centroid.coords[0])
    towards_street = lane_points[np.argmin(np.linalg.norm(lane_points - c, axis=1))] - c
    d = towards_street / np.linalg.norm(towards_street)
    reach = math.sqrt(building.area)
    eye = c + d * (reach + 6.0)
    car_at = c - d * (reach + 4.0)
    yaw = math.atan2(-d[1], -d[0])
    pose = camera.pose(eye[0], eye[1], yaw)
    # the camera mount is 0.6 m ahead of the "ego" centre; nothing else matters here
    frame = renderer.render(snap([car(car_at[0], car_at[1], yaw + 0.3)]), pose, lighting(preset("ClearNoon")))
    uv, depth = camera.project(pose, np.array([[car_at[0], car_at[1], 0.75]]))
    u, v = int(uv[0, 0]), int(uv[0, 1])
    assert 0 <= u < camera.width and 0 <= v < camera.height
    assert not (frame.labels == classes.ID["Vehicles"]).any()
    assert frame.labels[v, u] == classes.ID["Building"]
    assert 0 < frame.depth[v, u] < depth[0] - 3.0


def test_weather_changes_colours_but_never_labels_or_depth(car, lane_view, snap, scene, towns_dir):
    world, camera, renderer = scene
    x, y, yaw = lane_view
    pose = camera.pose(x, y, yaw)
    snap = snap([car(x + 20 * math.cos(yaw), y + 20 * math.sin(yaw), yaw)])
    frames = {
        name: renderer.render(snap, pose, lighting(preset(name)), seed=3)
        for name in ("ClearNoon", "ClearSunset", "ClearNight", "HardRainNoon", "FogNoon")
    }
    ref = frames["ClearNoon"]
    for name, frame in frames.items():
        assert np.array_equal(frame.labels, ref.labels), name
        assert np.array_equal(frame.depth, ref.depth), name
    assert not np.array_equal(frames["HardRainNoon"].rgb, ref.rgb)
    luminance = {n: float(f.rgb.astype(float).mean()) for n, f in frames.items()}
    assert luminance["ClearNight"] < luminance["ClearSunset"] < luminance["ClearNoon"]


def test_fog_lowers_contrast_more_far_away(lane_view, snap, scene, towns_dir):
    world, camera, renderer = scene
    x, y, yaw = lane_view
    pose = camera.pose(x, y, yaw)
    clear = renderer.render(snap(), pose, lighting(preset("ClearNoon")))
    fog = renderer.render(snap(), pose, lighting(preset("FogNoon")))
    gray_c, gray_f = clear.rgb.astype(float).mean(axis=2), fog.rgb.astype(float).mean(axis=2)
    near = (clear.depth > 0) & (clear.depth < 12)
    far = clear.depth > 35
    assert near.sum() > 50 and far.sum() > 50

    def kept(mask):
        return gray_f[mask].std() / max(gray_c[mask].std(), 1e-6)

    assert kept(far) < kept(near)


def test_lamps_and_headlights_light_the_road_at_night(lane_view, snap, scene, monkeypatch):
    # the world shader has its point and spot light loops only in a variant for frames with
    # such lights: a night frame must get them, and a day frame between must change nothing
    from simdata.render import renderer as render_module

    world, camera, renderer = scene
    pose = camera.pose(*lane_view)
    night = lighting(preset("ClearNight"))
    lit = renderer.render(snap(), pose, night)
    renderer.render(snap(), pose, lighting(preset("ClearNoon")))
    assert np.array_equal(renderer.render(snap(), pose, night).rgb, lit.rgb)
    monkeypatch.setattr(render_module, "HEADLIGHT_INTENSITY", 0.0)
    monkeypatch.setattr(render_module, "LAMP_INTENSITY", 0.0)
    dark = renderer.render(snap(), pose, night)
    road = lit.labels == classes.ID["Road"]
    assert road.sum() > 100
    assert lit.rgb[road].astype(float).mean() > dark.rgb[road].astype(float).mean() + 5


def test_same_inputs_give_identical_frames(lane_view, snap, scene, towns_dir):
    world, camera, renderer = scene
    x, y, yaw = lane_view
    pose = camera.pose(x, y, yaw)
    light = lighting(preset("SoftRainSunset"))
    a = renderer.render(snap(), pose, light, seed=9)
    b = renderer.render(snap(), pose, light, seed=9)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.labels, b.labels)


def test_traffic_light_heads_show_the_sumo_state(snap, scene):
    world, camera, renderer = scene
    head = world.signals[0]
    facing = np.array([math.cos(head.yaw_rad), math.sin(head.yaw_rad)])
    eye = np.array(head.position[:2]) + facing * 9.0
    look_up = Camera(camera.width, camera.height, pitch_deg=-14.0)  # same size, pitched up
    pose = look_up.pose(
        eye[0] - 0.6 * math.cos(head.yaw_rad + math.pi),
        eye[1] - 0.6 * math.sin(head.yaw_rad + math.pi),
        head.yaw_rad + math.pi,
    )
    colours = {}
    for state in ("r", "G"):
        lights = {tls: state * 64 for tls in {h.tls for h in world.signals}}
        frame = renderer.render(snap(lights=lights), pose, lighting(preset("CloudyNoon")))
        mask = frame.labels == classes.ID["TrafficLight"]
        assert mask.sum() > 5
        colours[state] = frame.rgb[mask].astype(float)
    red_r = (colours["r"][:, 0] - colours["r"][:, 1]).max()
    green_g = (colours["G"][:, 1] - colours["G"][:, 0]).max()
    assert red_r > 80 and green_g > 80
    assert (colours["G"][:, 0] - colours["G"][:, 1]).max() < 40  # no red lamp lit on green


def test_the_sky_gradient_follows_the_camera_pitch(lane_view, snap, scene, towns_dir):
    # Camera.pitch_deg is positive looking down; the sky takes Camera.view_elevation_rad,
    # positive looking up. Looking down, the top rows are near the horizon and take its
    # colour; looking up, they are nearer the zenith and take more of the zenith's.
    world, camera, renderer = scene
    x, y, yaw = lane_view
    light = lighting(preset("ClearNoon"))
    horizon, zenith = np.array(light.sky_horizon_rgb), np.array(light.sky_zenith_rgb)
    share = {}
    for pitch in (15.0, -15.0):
        pose = Camera(camera.width, camera.height, pitch_deg=pitch).pose(x, y, yaw)
        frame = renderer.render(snap(), pose, light)
        top = frame.rgb[:4][frame.labels[:4] == classes.ID["Sky"]].astype(float) / 255.0
        assert len(top) > 20
        # where the top rows' sky lies between the horizon (0) and the zenith (1) colours
        share[pitch] = float(np.mean((top - horizon) @ (zenith - horizon)) / np.sum((zenith - horizon) ** 2))
    assert share[15.0] < share[-15.0] - 0.2, share
    down = Camera(camera.width, camera.height, pitch_deg=15.0).pose(x, y, yaw)
    assert Camera.view_elevation_rad(down) == pytest.approx(-math.radians(15.0))
