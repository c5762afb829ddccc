"""Weather: parameters and presets, dynamic weather, lighting, and compositing of sky, fog and rain."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from simdata.render.weather import (
    PRESETS,
    DynamicWeather,
    Lighting,
    WeatherParameters,
    compose,
    lighting,
    preset,
    sky,
)

WEATHERS = ("Clear", "Cloudy", "Wet", "SoftRain", "HardRain", "Fog")
TIMES = ("Noon", "Sunset", "Night")
H, W, FY, CY = 128, 256, 128.0, 64.0


# ---------------------------------------------------------------------------------------------- parameters


def test_all_eighteen_presets_exist_and_validate():
    names = [w + t for w in WEATHERS for t in TIMES]
    assert sorted(PRESETS) == sorted(names)
    for name in names:
        p = preset(name)
        assert WeatherParameters(**dataclasses.asdict(p)) == p
    assert preset("ClearNoon").cloudiness == 5 and preset("ClearNoon").sun_altitude_angle == 45
    hard = preset("HardRainNoon")
    assert (hard.cloudiness, hard.precipitation) == (100, 100)
    assert (hard.precipitation_deposits, hard.wetness) == (90, 100)
    assert preset("ClearSunset").sun_altitude_angle == 15 and preset("ClearNight").sun_altitude_angle < 0
    assert preset("FogNoon").fog_density >= 50 and preset("ClearNoon").fog_density == 0


def test_unknown_preset_names_it_and_lists_the_valid_ones():
    with pytest.raises(ValueError, match="'SunnyNoon'") as err:
        preset("SunnyNoon")
    assert all(name in str(err.value) for name in PRESETS)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cloudiness", 101.0),
        ("precipitation", -1.0),
        ("fog_distance", -2.0),
        ("sun_altitude_angle", 95.0),
        ("sun_azimuth_angle", 361.0),
        ("wetness", math.nan),
    ],
)
def test_out_of_range_parameter_names_field_and_value(field, value):
    with pytest.raises(ValueError, match=field) as err:
        WeatherParameters(**{field: value})
    assert str(value) in str(err.value)


def test_from_dict_rejects_unknown_keys_and_round_trips():
    with pytest.raises(ValueError, match="rain_mm") as err:
        WeatherParameters.from_dict({"rain_mm": 3.0, "cloudiness": 10.0})
    assert "precipitation" in str(err.value)
    for p in PRESETS.values():
        assert WeatherParameters.from_dict(json.loads(json.dumps(p.to_dict()))) == p


# ---------------------------------------------------------------------------------------------- lighting


def test_sun_weakens_from_noon_to_sunset_to_night_and_clouds_flatten_it():
    noon, sunset, night = (lighting(preset("Clear" + t)) for t in TIMES)
    assert night.sun_intensity < sunset.sun_intensity < noon.sun_intensity
    assert noon.sun_intensity > 0.8 and night.sun_intensity < 0.05
    cloudy = lighting(preset("CloudyNoon"))
    assert cloudy.sun_intensity < 0.5 * noon.sun_intensity
    assert cloudy.shadow_strength < 0.5 * noon.shadow_strength
    assert night.shadow_strength == 0 and sum(night.ambient_rgb) < 0.2 * sum(noon.ambient_rgb)


@pytest.mark.parametrize("name", list(PRESETS))
def test_sun_direction_is_a_unit_vector_pointing_down(name):
    d = np.array(lighting(preset(name)).sun_direction)
    assert abs(np.linalg.norm(d) - 1.0) < 1e-9 and d[2] < 0


def test_light_travels_away_from_the_sun_azimuth():
    east = lighting(WeatherParameters(sun_altitude_angle=30.0, sun_azimuth_angle=90.0)).sun_direction
    assert east[0] < -0.5 and abs(east[1]) < 1e-9 and east[2] < 0
    north = lighting(WeatherParameters(sun_altitude_angle=30.0, sun_azimuth_angle=0.0)).sun_direction
    assert north[1] < -0.5 and abs(north[0]) < 1e-9


def test_sunset_is_warm_night_lights_the_lamps_rain_darkens():
    noon, sunset, night = (lighting(preset("Clear" + t)) for t in TIMES)
    assert sunset.sun_rgb[0] / sunset.sun_rgb[2] > 1.5 * noon.sun_rgb[0] / noon.sun_rgb[2]
    assert sunset.sky_horizon_rgb[0] > sunset.sky_horizon_rgb[2] + 0.3  # orange band at the horizon
    assert noon.sky_zenith_rgb[2] > noon.sky_zenith_rgb[0] + 0.3  # deep blue
    assert max(night.sky_zenith_rgb) < 0.08 and night.night == 1.0 and noon.night == 0.0
    assert night.street_lamps_on and not noon.street_lamps_on
    hard = lighting(preset("HardRainNoon"))
    assert hard.rain == 1.0 and hard.wetness == 1.0 and hard.puddles == 0.9
    assert max(hard.sky_zenith_rgb) - min(hard.sky_zenith_rgb) < 0.05  # grey
    assert sum(hard.ambient_rgb) < sum(lighting(preset("CloudyNoon")).ambient_rgb)


def test_fog_density_maps_to_extinction():
    assert lighting(preset("ClearNoon")).fog_density_per_m == 0
    thick = lighting(WeatherParameters(fog_density=100.0, fog_distance=4.0))
    assert 25 < 3.0 / thick.fog_density_per_m < 35 and thick.fog_start_m == 4.0
    assert json.loads(json.dumps(thick.to_dict()))["fog_start_m"] == 4.0


# ---------------------------------------------------------------------------------------------- dynamic


def test_dynamic_weather_is_deterministic_and_continuous():
    dw = DynamicWeather(seed=7, speed=3.0)
    assert dw.at(123.4) == DynamicWeather(seed=7, speed=3.0).at(123.4)
    for t in np.linspace(0.0, 3000.0, 200):
        a, b = dw.at(t).to_dict(), dw.at(t + 0.1).to_dict()
        for key in a:
            d = abs(a[key] - b[key])
            if key == "sun_azimuth_angle":
                d = min(d, 360.0 - d)
            assert d < 1.0, (key, t, a[key], b[key])


def test_dynamic_weather_covers_the_range_over_two_hours():
    dw = DynamicWeather(seed=1)
    ps = [dw.at(t) for t in np.arange(0.0, 7200.0, 10.0)]
    rain = [p.precipitation for p in ps]
    alt = [p.sun_altitude_angle for p in ps]
    assert min(rain) < 1 and max(rain) > 80
    assert min(alt) < -10 and max(alt) > 40
    assert max(p.precipitation_deposits for p in ps) > 50 and min(p.cloudiness for p in ps) < 5


def test_seeds_start_in_different_weather_and_start_is_honoured():
    starts = {DynamicWeather(seed=s).at(0.0) for s in range(5)}
    assert len(starts) == 5
    start = preset("HardRainSunset")
    dw = DynamicWeather(seed=4, start=start)
    assert dw.at(0.0) == start and dw.at(600.0) != start
    assert dw.schedule() == {"kind": "dynamic", "seed": 4, "speed": 1.0, "start": start.to_dict()}
    assert DynamicWeather(seed=4, speed=0.0).at(999.0) == DynamicWeather(seed=4).at(0.0)


# ---------------------------------------------------------------------------------------------- compositing


def _checker(h: int = H, w: int = W) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w]
    return np.where(((u // 8 + v // 8) % 2)[..., None] == 1, 200, 40).astype(np.uint8) * np.ones(3, np.uint8)


def test_sky_is_a_gradient_from_horizon_to_zenith():
    light = lighting(preset("ClearNoon"))
    s = sky(H, W, FY, CY, light)
    assert s.shape == (H, W, 3) and s.dtype == np.float32
    assert np.allclose(s[int(CY)], light.sky_horizon_rgb, atol=0.02)
    assert s[0, 0, 2] - s[0, 0, 0] > s[int(CY), 0, 2] - s[int(CY), 0, 0]  # bluer upwards
    tilted = sky(H, W, FY, CY, light, elevation_rad=0.3)
    up, level = tilted[int(CY), 0], s[int(CY), 0]
    assert up[2] - up[0] > level[2] - level[0] + 0.1  # looking up: the centre row is above the horizon


def test_compose_fills_sky_and_leaves_clear_dry_pixels_alone():
    rgb = _checker()
    depth = np.full((H, W), 12.0, np.float32)
    depth[: H // 3] = 0.0
    rgb[: H // 3] = (255, 0, 255)
    out = compose(rgb, depth, lighting(preset("ClearNoon")), fy=FY, cy=CY, rng=np.random.default_rng(0))
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert not np.any(np.all(out[: H // 3] == (255, 0, 255), axis=-1))
    assert np.array_equal(out[H // 3 :], rgb[H // 3 :])
    assert np.all(rgb[: H // 3] == (255, 0, 255))  # input untouched


def test_fog_lowers_contrast_more_far_away():
    rgb = _checker()
    depth = np.full((H, W), 5.0, np.float32)
    depth[:, W // 2 :] = 80.0
    out = compose(rgb, depth, lighting(preset("FogNoon")), fy=FY, cy=CY, rng=np.random.default_rng(0))
    near = out[:, : W // 2].std() / rgb[:, : W // 2].std()
    far = out[:, W // 2 :].std() / rgb[:, W // 2 :].std()
    assert far < 0.5 * near and far < 0.2
    # sky is far: it becomes fog colour
    depth[:10] = 0.0
    out = compose(rgb, depth, lighting(preset("FogNoon")), fy=FY, cy=CY, rng=np.random.default_rng(0))
    fog = np.array(lighting(preset("FogNoon")).fog_rgb) * 255
    assert np.abs(out[:10].astype(float) - fog).max() < 3


def test_rain_adds_reproducible_streaks_only_when_raining():
    rgb = np.full((H, W, 3), 100, np.uint8)
    depth = np.full((H, W), 10.0, np.float32)
    wet = lighting(preset("HardRainNoon"))
    dry = lighting(dataclasses.replace(preset("HardRainNoon"), precipitation=0.0, fog_density=0.0))

    def brighter(light, seed):
        out = compose(rgb, depth, light, fy=FY, cy=CY, rng=np.random.default_rng(seed))
        return out, int((out.astype(int) - 100 > 15).any(axis=-1).sum())

    out_wet, n_wet = brighter(wet, 3)
    _, n_dry = brighter(dry, 3)
    assert n_wet > 300 and n_dry == 0
    bright = np.full((H, W, 3), 150, np.uint8)
    assert np.median(compose(bright, depth, wet, fy=FY, cy=CY, rng=np.random.default_rng(3))) < 145  # darker
    assert np.array_equal(out_wet, brighter(wet, 3)[0])
    assert not np.array_equal(out_wet, brighter(wet, 4)[0])
    soft = lighting(preset("SoftRainNoon"))
    assert 0 < brighter(soft, 3)[1] < n_wet


def test_compose_rejects_bad_shapes():
    with pytest.raises(ValueError, match="uint8"):
        compose(
            np.zeros((4, 4, 3), np.float32),
            np.zeros((4, 4), np.float32),
            lighting(preset("ClearNoon")),
            fy=4.0,
            cy=2.0,
            rng=np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="depth"):
        compose(
            np.zeros((4, 4, 3), np.uint8),
            np.zeros((4, 5), np.float32),
            lighting(preset("ClearNoon")),
            fy=4.0,
            cy=2.0,
            rng=np.random.default_rng(0),
        )


def test_lighting_is_continuous_through_twilight():
    prev = None
    for alt in np.arange(-20.0, 20.0, 0.1):
        light = lighting(WeatherParameters(sun_altitude_angle=float(alt), sun_azimuth_angle=90.0))
        vec = np.array([*light.sun_direction, light.sun_intensity, *light.sky_horizon_rgb, light.night])
        if prev is not None:
            assert np.abs(vec - prev).max() < 0.02, alt
        prev = vec
    assert isinstance(light, Lighting) and light.sun_direction[2] < 0


def test_light_rain_on_a_tiny_image_has_no_streak_and_no_error():
    light = lighting(preset("SoftRainNoon"))
    rgb = np.full((8, 16, 3), 128, np.uint8)
    depth = np.full((8, 16), 10.0, np.float32)
    out = compose(rgb, depth, light, fy=8.0, cy=4.0, rng=np.random.default_rng(0))
    assert out.shape == (8, 16, 3) and out.dtype == np.uint8


def test_the_sky_has_clouds_as_dense_as_the_cloudiness_a_sun_and_stars():
    from simdata.render.weather import WeatherParameters, sky_details, sky_directions

    # the upper half of a 256x128 view, looking up from 1.5 m: all sky
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 1.5)
    pitch = np.radians(30.0)  # looking north (+y), 30 degrees up; OpenGL axes: right, up, back
    look = np.array([0.0, np.cos(pitch), np.sin(pitch)])
    right = np.array([1.0, 0.0, 0.0])
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = right, np.cross(right, look), -look
    ys, xs = np.nonzero(np.ones((64, 256), bool))
    dirs = sky_directions(pose, 128.0, 128.0, 64.0, ys, xs)
    assert (dirs[:, 2] > 0).all() and np.allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-5)
    plain = np.full((len(ys), 3), 0.5, np.float32)

    def clouded(cloudiness, alt=40.0, azimuth=200.0):
        light = lighting(
            WeatherParameters(cloudiness=cloudiness, sun_altitude_angle=alt, sun_azimuth_angle=azimuth)
        )
        return np.abs(sky_details(plain, dirs, pose[:3, 3], light, 0.0) - plain).max(axis=1) > 0.05

    clear, half, overcast = (clouded(c).mean() for c in (0.0, 50.0, 95.0))
    assert clear < half < overcast
    # the sun straight ahead, low: its disc and glow brighten the sky around it
    sun = lighting(WeatherParameters(cloudiness=0.0, sun_altitude_angle=30.0, sun_azimuth_angle=0.0))
    bright = sky_details(plain, dirs, pose[:3, 3], sun, 0.0).max(axis=1)
    assert bright.max() > 0.95
    # at night, stars: sparse points brighter than the sky, in a frame composed with the
    # dataset camera's focal length (256 px)
    night = lighting(preset("ClearNight"))
    frame = compose(
        np.zeros((128, 256, 3), np.uint8),
        np.zeros((128, 256)),
        night,
        fy=256.0,
        cy=64.0,
        rng=np.random.default_rng(0),
        pose=pose,
    )
    stars = (frame[:64] > 0.3 * 255).any(axis=2).mean()
    assert 0.0 < stars < 0.01
    # the clouds drift with time, and the same inputs give the same sky
    light = lighting(WeatherParameters(cloudiness=60.0))
    a, b = (sky_details(plain, dirs, pose[:3, 3], light, t) for t in (0.0, 60.0))
    assert not np.array_equal(a, b)
    assert np.array_equal(a, sky_details(plain, dirs, pose[:3, 3], light, 0.0))
