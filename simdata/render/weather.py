"""Weather and time of day: CARLA-style parameters, presets, dynamic weather, lighting and compositing."""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

# name: (low, high); high None means unbounded above
_RANGES: dict[str, tuple[float, float | None]] = {
    **dict.fromkeys(
        ("cloudiness", "precipitation", "precipitation_deposits", "wetness", "fog_density"), (0.0, 100.0)
    ),
    "fog_distance": (0.0, None),
    "sun_altitude_angle": (-90.0, 90.0),
    "sun_azimuth_angle": (0.0, 360.0),
}


@dataclass(frozen=True)
class WeatherParameters:
    """Weather and sun position, named and ranged like CARLA's `carla.WeatherParameters`.

    Attributes:
        cloudiness: Cloud cover, 0..100.
        precipitation: Rain intensity, 0..100.
        precipitation_deposits: Puddle coverage of the road, 0..100.
        wetness: Wetness of surfaces, 0..100.
        fog_density: Fog thickness, 0..100 (100: visibility about 30 m).
        fog_distance: Distance from the camera where fog starts, metres (>= 0).
        sun_altitude_angle: Sun elevation in degrees, -90..90; negative is below the horizon.
        sun_azimuth_angle: Compass bearing of the sun in degrees, 0..360 (0 north, 90 east).
    """

    cloudiness: float = 0.0
    precipitation: float = 0.0
    precipitation_deposits: float = 0.0
    wetness: float = 0.0
    fog_density: float = 0.0
    fog_distance: float = 0.0
    sun_altitude_angle: float = 45.0
    sun_azimuth_angle: float = 0.0

    def __post_init__(self) -> None:
        for name, (low, high) in _RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"weather {name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value >= low and (high is None or value <= high)):
                span = f"[{low:g}, {high:g}]" if high is not None else f">= {low:g}"
                raise ValueError(f"weather {name} must be in {span}, got {value}")

    def to_dict(self) -> dict[str, float]:
        """Returns the parameters as a JSON-ready dict of floats."""
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WeatherParameters:
        """Builds parameters from a dict such as `to_dict()` gives; missing keys take defaults.

        Raises:
            ValueError: On unknown keys (naming them and the valid ones) or invalid values.
        """
        unknown = sorted(set(data) - set(_RANGES))
        if unknown:
            raise ValueError(f"unknown weather key(s) {unknown}; valid keys: {list(_RANGES)}")
        return cls(**data)


# ---------------------------------------------------------------------------------------------- presets

# cloudiness, precipitation, deposits, wetness, fog_density, fog_distance (CARLA 0.9.15 values where
# they exist; wetness and clouds made consistent across times of day; Fog is ours).
_WEATHERS: dict[str, tuple[float, float, float, float, float, float]] = {
    "Clear": (5.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "Cloudy": (60.0, 0.0, 0.0, 0.0, 3.0, 0.0),
    "Wet": (5.0, 0.0, 50.0, 60.0, 2.0, 0.0),
    "SoftRain": (60.0, 30.0, 50.0, 60.0, 3.0, 0.0),
    "HardRain": (100.0, 100.0, 90.0, 100.0, 7.0, 0.0),
    "Fog": (60.0, 0.0, 0.0, 20.0, 55.0, 10.0),
}
# sun altitude, azimuth [deg]
_TIMES: dict[str, tuple[float, float]] = {"Noon": (45.0, 180.0), "Sunset": (15.0, 270.0), "Night": (-40.0, 0)}

PRESETS: dict[str, WeatherParameters] = {
    w + t: WeatherParameters(c, p, d, wet, fd, fdist, alt, az)
    for w, (c, p, d, wet, fd, fdist) in _WEATHERS.items()
    for t, (alt, az) in _TIMES.items()
}


def preset(name: str) -> WeatherParameters:
    """Returns the named preset, e.g. "ClearNoon", "WetSunset", "FogNight".

    Raises:
        ValueError: If `name` is not a preset; the message lists the valid names.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown weather preset {name!r}; valid: {', '.join(PRESETS)}") from None


# ---------------------------------------------------------------------------------------------- dynamic

_STORM_PERIODS_S = (600.0, 1630.0)  # two incommensurate cycles so the weather never repeats exactly
_STORM_WEIGHTS = (0.7, 0.3)
_SUN_PERIOD_S = 900.0  # one day -> sunset -> night -> day cycle
_SUN_MEAN_DEG, _SUN_AMPLITUDE_DEG = 20.0, 50.0  # altitude swings between -30 and 70 degrees
_AZIMUTH_DEG_PER_S = 0.2
_START_BLEND_S = 60.0  # a given start fades into the cycle with this time constant
_WET_LAG_S = 90.0  # surfaces stay wet this long after the rain
_PUDDLE_LAGS_S = (30.0, 150.0)  # puddles form after, and outlast, the rain


def _storm(phases: tuple[float, ...], t_s: float) -> float:
    w1, w2 = (2.0 * math.pi / p for p in _STORM_PERIODS_S)
    a1, a2 = _STORM_WEIGHTS
    return a1 * math.sin(w1 * t_s + phases[0]) + a2 * math.sin(w2 * t_s + phases[1])


def _ramp(x: float, x0: float, x1: float, top: float = 1.0) -> float:
    return min(max((x - x0) / (x1 - x0), 0.0), top)


@functools.lru_cache(maxsize=256)
def _phases(seed: int, start: WeatherParameters | None) -> tuple[float, float, float, float]:
    """Storm phases, sun phase and azimuth at t = 0; solved so the cycle passes near `start`."""
    rng = np.random.default_rng(seed)
    p1, p2, ps, az = rng.uniform(0.0, 2.0 * math.pi, 3).tolist() + [float(rng.uniform(0.0, 360.0))]
    if start is None:
        return p1, p2, ps, az
    # storm value that would produce the start's clouds and rain
    if start.precipitation > 0:
        x0 = 0.3 + 0.6 * start.precipitation / 100.0
    else:
        x0 = min(-0.5 + start.cloudiness / 100.0, 0.3)
    s1 = max(-1.0, min(1.0, (x0 - _STORM_WEIGHTS[1] * math.sin(p2)) / _STORM_WEIGHTS[0]))
    p1 = math.asin(s1) if p1 < math.pi else math.pi - math.asin(s1)  # rising or falling, by seed
    ss = max(-1.0, min(1.0, (start.sun_altitude_angle - _SUN_MEAN_DEG) / _SUN_AMPLITUDE_DEG))
    ps = math.asin(ss) if ps < math.pi else math.pi - math.asin(ss)
    return p1, p2, ps, start.sun_azimuth_angle


@dataclass(frozen=True)
class DynamicWeather:
    """Weather that changes over an episode, the way CARLA's `dynamic_weather.py` example does.

    A storm variable rises and falls; clouds lead it, rain follows it, wetness and puddles lag it, and
    haze thickens in heavy rain. The sun's azimuth advances steadily while its altitude oscillates, so
    long episodes see day, sunset and night. `at` is a pure function of the fields and the time.

    Attributes:
        seed: Chooses the phases of all cycles (different seeds start in different weather).
        speed: CARLA's speed factor: simulated weather time runs `speed` times faster than `t_s`.
        start: Optional parameters at t = 0 (e.g. a preset); they fade into the cycle over about a
            minute of weather time. Sun position is matched exactly where the cycle's range allows.
    """

    seed: int = 0
    speed: float = 1.0
    start: WeatherParameters | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"dynamic weather seed must be an integer >= 0, got {self.seed!r}")
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise ValueError(f"dynamic weather speed must be finite and >= 0, got {self.speed}")

    def at(self, t_s: float) -> WeatherParameters:
        """Returns the weather `t_s` seconds into the episode (deterministic, continuous in `t_s`)."""
        p1, p2, ps, az0 = _phases(self.seed, self.start)
        t = float(t_s) * self.speed
        x = _storm((p1, p2), t)
        x_wet = max(x, _storm((p1, p2), t - _WET_LAG_S))
        x_pud = max(_storm((p1, p2), t - lag) for lag in _PUDDLE_LAGS_S)
        alt = _SUN_MEAN_DEG + _SUN_AMPLITUDE_DEG * math.sin(2.0 * math.pi * t / _SUN_PERIOD_S + ps)
        values = {
            "cloudiness": 100.0 * _ramp(x, -0.5, 0.5),
            "precipitation": 100.0 * _ramp(x, 0.3, 0.9),
            "precipitation_deposits": 100.0 * _ramp(x_pud, 0.4, 0.85, top=0.9),
            "wetness": 100.0 * _ramp(x_wet, 0.2, 0.55),
            "fog_density": 12.0 * _ramp(x, 0.35, 1.0),
            "fog_distance": 0.0,
            "sun_altitude_angle": alt,
        }
        if self.start is not None:
            w = math.exp(-t / _START_BLEND_S)
            values = {k: w * getattr(self.start, k) + (1.0 - w) * v for k, v in values.items()}
        values["sun_azimuth_angle"] = (az0 + _AZIMUTH_DEG_PER_S * t) % 360.0
        return WeatherParameters(
            **{k: float(min(max(v, _RANGES[k][0]), _RANGES[k][1] or math.inf)) for k, v in values.items()}
        )

    def schedule(self) -> dict[str, Any]:
        """Describes this weather for episode.json."""
        start = None if self.start is None else self.start.to_dict()
        return {"kind": "dynamic", "seed": self.seed, "speed": float(self.speed), "start": start}


# ---------------------------------------------------------------------------------------------- lighting

RGB = tuple[float, float, float]

# clear-sky colours (sRGB) keyed by sun altitude [deg]
_SKY_ALT_DEG = (-18.0, -6.0, 0.0, 15.0, 30.0, 45.0)
_SKY_ZENITH = (
    (0.01, 0.015, 0.045),
    (0.04, 0.06, 0.16),
    (0.13, 0.18, 0.38),
    (0.22, 0.33, 0.60),
    (0.20, 0.38, 0.74),
    (0.16, 0.37, 0.78),
)
_SKY_HORIZON = (
    (0.03, 0.04, 0.08),
    (0.26, 0.16, 0.22),
    (0.86, 0.44, 0.30),
    (0.98, 0.62, 0.40),
    (0.80, 0.78, 0.80),
    (0.64, 0.77, 0.92),
)
# overcast sky brightness by the same altitudes
_GREY_LUM = (0.03, 0.07, 0.20, 0.42, 0.55, 0.64)


def _smoothstep(e0: float, e1: float, x: float) -> float:
    t = min(max((x - e0) / (e1 - e0), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a: Any, b: Any, w: float) -> np.ndarray:
    return np.asarray(a, dtype=np.float64) * (1.0 - w) + np.asarray(b, dtype=np.float64) * w


def _rgb(v: np.ndarray) -> RGB:
    return tuple(float(x) for x in np.clip(v, 0.0, 1.0))  # type: ignore[return-value]


def _interp_rgb(alt: float, table: tuple[RGB, ...]) -> np.ndarray:
    return np.array([np.interp(alt, _SKY_ALT_DEG, col) for col in np.asarray(table).T])


@dataclass(frozen=True)
class Lighting:
    """What the renderer and the compositor need to light a frame, derived from `WeatherParameters`.

    Attributes:
        sun_direction: Unit vector from the key light towards the scene (x east, y north, z up). By day the
            sun; at night a moon mirrored above the horizon at the sun's azimuth. Always points down.
        sun_rgb: Key light colour, linear, max component 1.
        sun_intensity: Key light strength (about 1 at clear noon, 0.02 at night).
        ambient_rgb: Sky fill light, linear.
        sky_zenith_rgb: Sky colour straight up, sRGB 0..1.
        sky_horizon_rgb: Sky colour at the horizon, sRGB 0..1.
        fog_rgb: Colour that fog fades to, sRGB 0..1.
        fog_density_per_m: Extinction coefficient [1/m]; visibility (5 % contrast) is 3 / this.
        fog_start_m: Distance where fog starts [m].
        rain: Rain intensity 0..1.
        wetness: Road darkening and shine 0..1.
        puddles: Puddle coverage 0..1.
        night: 0 by day, 1 at full night, in between during twilight.
        street_lamps_on: Whether street lamps (and headlights) should be lit.
        shadow_strength: How dark shadows are relative to lit ground, 0..1.
        cloudiness: Cloud cover 0..1 (the clouds drawn in the sky).
    """

    sun_direction: tuple[float, float, float]
    sun_rgb: RGB
    sun_intensity: float
    ambient_rgb: RGB
    sky_zenith_rgb: RGB
    sky_horizon_rgb: RGB
    fog_rgb: RGB
    fog_density_per_m: float
    fog_start_m: float
    rain: float
    wetness: float
    puddles: float
    night: float
    street_lamps_on: bool
    shadow_strength: float
    cloudiness: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Returns the lighting as a JSON-ready dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


def lighting(params: WeatherParameters) -> Lighting:
    """Derives the lighting of a frame from weather parameters.

    Args:
        params: The weather.

    Returns:
        Sun, sky fill, sky colours, fog and surface conditions for the renderer and `compose`.
    """
    alt = params.sun_altitude_angle
    c = params.cloudiness / 100.0
    rain = params.precipitation / 100.0
    deposits = params.precipitation_deposits / 100.0
    night = _smoothstep(6.0, -12.0, alt)
    warm = _smoothstep(35.0, 3.0, alt)  # how low (and so how orange) the sun is

    elev = math.radians(max(abs(alt), 2.0))
    az = math.radians(params.sun_azimuth_angle)
    direction = (-math.sin(az) * math.cos(elev), -math.cos(az) * math.cos(elev), -math.sin(elev))

    cloud_t = math.exp(-2.3 * c**1.3)  # share of direct light that gets through the clouds
    rain_dim = 1.0 - 0.3 * rain
    clear_sun = min(max(math.sin(math.radians(alt)), 0.0) / math.sin(math.radians(45.0)), 1.3)
    sun_intensity = (clear_sun + 0.02 * night) * cloud_t * rain_dim
    sun = _mix((1.0, 0.96, 0.88), (1.0, 0.52, 0.24), warm)
    sun = _mix(sun, (1.0, 0.97, 0.94), 0.6 * c)
    sun = _mix(sun, (0.55, 0.66, 1.0), night)
    sun /= sun.max()

    amb_level = (0.03 + 0.32 * _smoothstep(-12.0, 45.0, alt)) * (1.0 - 0.3 * c) * rain_dim
    tint = _mix((0.84, 0.95, 1.2), (1.05, 0.88, 0.95), warm)
    tint = _mix(tint, (1.0, 1.0, 1.02), 0.8 * c)
    tint = _mix(tint, (0.7, 0.8, 1.3), night)
    ambient = tint * amb_level

    zenith, horizon = _interp_rgb(alt, _SKY_ZENITH), _interp_rgb(alt, _SKY_HORIZON)
    grey = float(np.interp(alt, _SKY_ALT_DEG, _GREY_LUM)) * (1.0 - 0.35 * rain)
    grey_h = _mix(np.full(3, grey * 1.08), horizon * grey * 1.08 / max(horizon.mean(), 1e-6), 0.3 * warm)
    k = c**0.6
    zenith = _mix(zenith, grey * np.array([0.97, 0.99, 1.03]), k)
    horizon = _mix(horizon, grey_h, k)
    lum = float(horizon.mean())
    fog = lum + 0.4 * (horizon - lum)

    shadow = 0.62 * cloud_t * _smoothstep(0.0, 8.0, alt) * rain_dim
    brightness = sun_intensity + float(ambient.mean())
    return Lighting(
        sun_direction=direction,
        sun_rgb=_rgb(sun),
        sun_intensity=float(sun_intensity),
        ambient_rgb=_rgb(ambient),
        sky_zenith_rgb=_rgb(zenith),
        sky_horizon_rgb=_rgb(horizon),
        fog_rgb=_rgb(fog),
        fog_density_per_m=0.1 * params.fog_density / 100.0,
        fog_start_m=float(params.fog_distance),
        rain=float(rain),
        wetness=float(1.0 - (1.0 - params.wetness / 100.0) * (1.0 - 0.7 * deposits)),
        puddles=float(deposits),
        night=float(night),
        street_lamps_on=bool(night > 0.3 or brightness < 0.2),
        shadow_strength=float(shadow),
        cloudiness=float(c),
    )


# ---------------------------------------------------------------------------------------------- compositing

_FOG_LAYER_M = 200.0  # looking up, a sky pixel sees this much fog divided by sin(elevation)
_SKY_FAR_M = 5000.0  # how far a sky pixel at or below the horizon counts for fog
_RAIN_STREAKS_PER_PX = 0.002  # at rain = 1
_STREAK_MAX_PX = 40


@functools.lru_cache(maxsize=64)
def _sky_rows(
    height: int, fy: float, cy: float, elevation_rad: float, light: Lighting
) -> tuple[np.ndarray, ...]:
    """Per-row sky colour (H, 1, 3) and, under fog, per-row fog transmittance (H, 1)."""
    v = np.arange(height, dtype=np.float64)
    elev = np.arctan((cy - v) / fy) + elevation_rad
    s = np.clip(np.sin(elev), 0.0, 1.0)
    w = (s**0.6)[:, None]
    zen, hor = np.asarray(light.sky_zenith_rgb), np.asarray(light.sky_horizon_rgb)
    rows = hor * (1.0 - w) + zen * w
    below = hor[None, :] * (1.0 - 0.25 * np.clip(-elev * 4.0, 0.0, 1.0))[:, None]  # ground haze
    rows = np.where((elev < 0)[:, None], below, rows)
    dist = np.minimum(_FOG_LAYER_M / np.maximum(s, 1e-6), _SKY_FAR_M)
    trans = np.exp(-light.fog_density_per_m * np.maximum(dist - light.fog_start_m, 0.0))
    out = (rows[:, None, :].astype(np.float32), trans[:, None].astype(np.float32))
    for a in out:  # shared by every caller: keep them read-only
        a.setflags(write=False)
    return out


def sky(
    height: int, width: int, fy: float, cy: float, light: Lighting, *, elevation_rad: float = 0.0
) -> np.ndarray:
    """Renders the sky gradient seen by a pinhole camera.

    Args:
        height: Image height [px].
        width: Image width [px].
        fy: Vertical focal length [px].
        cy: Principal point row [px].
        light: The lighting (its sky colours).
        elevation_rad: The view's elevation, positive looking up [rad] (Camera.view_elevation_rad).

    Returns:
        (height, width, 3) float32 sRGB in 0..1, horizon colour blending to zenith colour by the
        elevation atan((cy - v) / fy) + elevation_rad of each row v.
    """
    rows, _ = _sky_rows(int(height), float(fy), float(cy), float(elevation_rad), light)
    return np.broadcast_to(rows, (int(height), int(width), 3)).copy()


def _rain_streaks(h: int, w: int, rain: float, rng: np.random.Generator) -> np.ndarray:
    """Alpha map (H, W) float64 of thin slanted streaks, antialiased across columns."""
    n = int(round(rain * _RAIN_STREAKS_PER_PX * h * w))
    length = rng.uniform(10.0, _STREAK_MAX_PX, n)
    x0 = rng.uniform(-0.2 * h, w, n)
    y0 = rng.uniform(-_STREAK_MAX_PX, h, n)
    slant = 0.18 + rng.normal(0.0, 0.03, n)
    strength = rng.uniform(0.5, 1.0, n)
    k = np.arange(_STREAK_MAX_PX, dtype=np.float64)[None, :]
    ys = np.floor(y0[:, None] + k).astype(np.int64)
    xs = x0[:, None] + slant[:, None] * k
    xi = np.floor(xs).astype(np.int64)
    fx = xs - xi
    along = np.sin(np.pi * np.minimum(k / length[:, None], 1.0)) * strength[:, None]  # fades at both ends
    ok = (ys >= 0) & (ys < h) & (xi >= -1) & (xi < w) & (k < length[:, None])
    ys, xi, fx, along = ys[ok], xi[ok], fx[ok], along[ok]
    idx = np.concatenate([ys * w + xi, ys * w + xi + 1])
    wts = np.concatenate([along * (1.0 - fx), along * fx])
    inside = np.concatenate([xi >= 0, xi + 1 < w])
    # float even when no streak falls inside (bincount of nothing is integer)
    alpha = np.bincount(idx[inside], weights=wts[inside], minlength=h * w).astype(np.float64, copy=False)
    np.minimum(alpha, 1.0, out=alpha)
    return alpha.reshape(h, w)


CLOUD_HEIGHT_M = 1500.0  # the cloud layer the sky's rays meet
CLOUD_SCALE_M = 900.0  # the size of its largest billows
WIND_MPS = (6.0, 2.0)  # how it drifts
SUN_RADIUS_RAD = math.radians(0.9)  # drawn larger than the true 0.27 deg so it shows at 512 px


def _lattice(seed: int) -> np.ndarray:
    return np.random.default_rng([seed, 4099]).random((256, 256), dtype=np.float32)


_LATTICE = _lattice(0)


def _value_noise(x: np.ndarray, y: np.ndarray, octaves: int = 4) -> np.ndarray:
    """Smooth noise in 0..1 at points (x, y), tiling every 256 units, several octaves."""
    total, norm, amp = np.zeros_like(x), 0.0, 1.0
    for _ in range(octaves):
        xi, yi = np.floor(x), np.floor(y)
        fx, fy = x - xi, y - yi
        fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        i0, j0 = xi.astype(np.int64) & 255, yi.astype(np.int64) & 255
        i1, j1 = (i0 + 1) & 255, (j0 + 1) & 255
        top = _LATTICE[j0, i0] * (1 - fx) + _LATTICE[j0, i1] * fx
        bottom = _LATTICE[j1, i0] * (1 - fx) + _LATTICE[j1, i1] * fx
        total += amp * (top * (1 - fy) + bottom * fy)
        norm += amp
        amp *= 0.5
        x, y = x * 2.03, y * 2.03
    return total / norm


def sky_details(
    sky_rgb: np.ndarray,
    directions: np.ndarray,
    eye: np.ndarray,
    light: Lighting,
    time_s: float,
) -> np.ndarray:
    """The sky's colour (N, 3) sRGB 0..1 at N sky pixels looking along world `directions`
    (N, 3, unit, z up) from `eye`, with clouds as dense as the cloudiness on a layer
    CLOUD_HEIGHT_M up drifting with the wind, the sun's disc and glow by day, and the moon
    at night (the stars are points: `compose` projects them, see STARS). `sky_rgb` is the
    plain gradient there."""
    out = np.array(sky_rgb, dtype=np.float32, copy=True)
    up = directions[:, 2]
    day = 1.0 - light.night
    # the sun (by day) or the moon (at night) is where the key light comes from
    to_light = -np.asarray(light.sun_direction, dtype=np.float32)
    angle = np.arccos(np.clip(directions @ to_light, -1.0, 1.0))
    veil = _veil(light)
    if day > 0.1:
        glow = np.exp(-((angle / math.radians(6.0)) ** 2))[:, None] * 0.35
        disc = (angle < SUN_RADIUS_RAD)[:, None] * 1.0
        sun = np.asarray(light.sun_rgb, dtype=np.float32)
        out += (glow + disc) * sun * (veil * day)
    else:
        disc = (angle < 0.7 * SUN_RADIUS_RAD)[:, None]
        out = np.where(disc, out + np.float32(0.55 * veil), out)
    if light.cloudiness > 0.02:
        seen = up > 0.01
        reach = CLOUD_HEIGHT_M / np.maximum(up[seen], 0.01)
        px = (eye[0] + directions[seen, 0] * reach + WIND_MPS[0] * time_s) / CLOUD_SCALE_M
        py = (eye[1] + directions[seen, 1] * reach + WIND_MPS[1] * time_s) / CLOUD_SCALE_M
        density = _value_noise(px, py)
        cover = light.cloudiness
        lo = 0.72 - 0.45 * cover  # more cover: more of the noise counts as cloud
        alpha = np.clip((density - lo) / 0.15, 0.0, 1.0) * np.clip(up[seen] * 6.0, 0.0, 1.0)
        # white billows by day, greyer and darker-bellied as the cover closes, dim at night
        lit = 0.08 + 0.92 * min(light.sun_intensity + 0.3, 1.0) * day
        shade = (lit * (0.98 - 0.4 * cover) * (1.1 - 0.4 * density))[:, None]
        tint = np.asarray(light.sky_horizon_rgb, dtype=np.float32) * 0.3 + 0.7
        cloud = np.clip(shade * tint, 0.0, 1.0).astype(np.float32)
        out[seen] = out[seen] * (1.0 - alpha[:, None]) + cloud * alpha[:, None]
    return np.clip(out, 0.0, 1.0)


def _veil(light: Lighting) -> float:
    """How much of the sun, moon and stars the clouds let through."""
    return 1.0 - 0.85 * light.cloudiness


SKY_DETAIL_STEP = 8  # clouds, sun and moon are computed on every 8th pixel and interpolated


def _star_catalogue(n: int = 3000) -> np.ndarray:
    """(n, 3) fixed unit directions above the horizon, uniform on the upper hemisphere."""
    rng = np.random.default_rng(20261216)
    z = rng.uniform(0.05, 1.0, n)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(a), r * np.sin(a), z])


STARS = _star_catalogue()


def _sky_detail_layer(
    h: int, w: int, fy: float, cy: float, rows: np.ndarray, pose: np.ndarray, light: Lighting, time_s: float
) -> np.ndarray:
    """(H, W, 3) float32: what clouds, the sun or moon and stars add to the sky gradient."""
    step = SKY_DETAIL_STEP
    gh, gw = -(-h // step), -(-w // step)
    gy = (np.arange(gh) + 0.5) * step - 0.5
    gx = (np.arange(gw) + 0.5) * step - 0.5
    ys, xs = np.repeat(gy, gw), np.tile(gx, gh)
    dirs = sky_directions(pose, fy, w / 2.0, cy, ys, xs)
    plain = rows[np.clip(np.rint(ys).astype(np.int64), 0, h - 1), 0]
    delta = (sky_details(plain, dirs, pose[:3, 3], light, time_s) - plain).reshape(gh, gw, 3)
    layer = cv2.resize(delta, (gw * step, gh * step), interpolation=cv2.INTER_LINEAR)[:h, :w]
    if light.night > 0.5:  # stars are points: the catalogue projected into the view
        cam = STARS @ np.asarray(pose, dtype=np.float64)[:3, :3]  # into camera axes
        front = cam[:, 2] < -1e-3
        u = fy * cam[front, 0] / -cam[front, 2] + w / 2.0
        v = -fy * cam[front, 1] / -cam[front, 2] + cy
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        layer[v[inside].astype(np.int64), u[inside].astype(np.int64)] += np.float32(
            0.6 * _veil(light) * light.night
        )
    return np.ascontiguousarray(layer, dtype=np.float32)


def sky_directions(
    pose: np.ndarray, fx: float, cx: float, cy: float, ys: np.ndarray, xs: np.ndarray
) -> np.ndarray:
    """World directions (N, 3), unit, of the pixel centres (ys, xs) of a pinhole camera at
    `pose` (4x4 world-from-camera, OpenGL axes)."""
    cam = np.stack([(xs + 0.5 - cx) / fx, -(ys + 0.5 - cy) / fx, -np.ones(len(xs))], axis=1)
    world = cam @ np.asarray(pose, dtype=np.float64)[:3, :3].T
    return (world / np.linalg.norm(world, axis=1, keepdims=True)).astype(np.float32)


_local = threading.local()


def _buffers(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-thread float32 work buffers (image, per-pixel, per-pixel); reused to avoid page faults."""
    bufs = getattr(_local, "buffers", None)
    if bufs is None or bufs[1].shape != (h, w):
        bufs = _local.buffers = (
            np.empty((h, w, 3), np.float32),
            np.empty((h, w), np.float32),
            np.empty((h, w), np.float32),
        )
    return bufs


def compose(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    light: Lighting,
    *,
    fy: float,
    cy: float,
    rng: np.random.Generator,
    elevation_rad: float = 0.0,
    pose: np.ndarray | None = None,
    time_s: float = 0.0,
) -> np.ndarray:
    """Adds sky, fog and rain to a rendered frame. Only colour changes; inputs are not modified.

    Args:
        rgb: (H, W, 3) uint8 rendered image, sRGB.
        depth_m: (H, W) linear depth [m]; 0 (or non-finite) where nothing was drawn (sky).
        light: The lighting of the frame.
        fy: Vertical focal length [px].
        cy: Principal point row [px].
        rng: Draws the rain streaks (a seeded generator reproduces them; unused without rain).
        elevation_rad: The view's elevation, positive looking up [rad] (Camera.view_elevation_rad).
        pose: The camera's 4x4 world-from-camera pose; with it the sky gets clouds, the sun
            or moon and stars (`sky_details`), without it the plain gradient.
        time_s: Simulation time [s], which the clouds drift with.

    Returns:
        (H, W, 3) uint8 composited image.

    Raises:
        ValueError: If the shapes or dtype are wrong.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or depth_m.shape != rgb.shape[:2]:
        raise ValueError(
            f"compose needs rgb (H, W, 3) uint8 and depth (H, W), got rgb {rgb.shape} "
            f"{rgb.dtype} and depth {depth_m.shape}"
        )
    h, w = depth_m.shape
    rows, sky_trans = _sky_rows(h, float(fy), float(cy), float(elevation_rad), light)
    is_sky = ~(depth_m > 0)
    fog_on, rain = light.fog_density_per_m > 0, light.rain
    # Channel-by-channel work on strided views: numpy broadcasts over a trailing axis of 3 slowly.
    layer = None
    if pose is not None and is_sky.any():
        layer = _sky_detail_layer(h, w, float(fy), float(cy), rows, pose, light, time_s)
    if not fog_on and rain <= 0 and layer is None:  # fast path: only the sky changes
        out = rgb.copy()
        rows_u8 = np.round(rows * 255.0).astype(np.uint8)
        for c in range(3):
            np.copyto(out[..., c], rows_u8[..., c], where=is_sky)
        return out
    img, px, tmp = _buffers(h, w)
    np.multiply(rgb, np.float32(1.0 / 255.0), out=img)
    for c in range(3):
        np.copyto(img[..., c], rows[..., c], where=is_sky)
        if layer is not None:
            np.add(img[..., c], layer[..., c], out=img[..., c], where=is_sky)
    if fog_on:  # transmittance T = exp(-sigma * max(depth - start, 0)); out = rgb T + fog (1 - T)
        np.subtract(depth_m, np.float32(light.fog_start_m), out=px, casting="same_kind")
        np.maximum(px, 0.0, out=px)
        px *= np.float32(-light.fog_density_per_m)
        np.exp(px, out=px)
        np.copyto(px, sky_trans, where=is_sky)
        for c, f in enumerate(light.fog_rgb):
            v = img[..., c]
            v -= np.float32(f)
            v *= px
            v += np.float32(f)
    if rain > 0:  # darken, a little haze, then streaks
        img *= np.float32(1.0 - 0.12 * rain)
        alpha = _rain_streaks(h, w, rain, rng)
        np.multiply(alpha, 0.3 + 0.25 * rain, out=px, casting="same_kind")
        lamps = 0.08 if light.street_lamps_on else 0.0
        for c, f in enumerate(light.fog_rgb):  # drops add the light they catch; strongest by day
            v = img[..., c]
            v += np.float32(0.08 * rain * f)
            np.multiply(px, np.float32(0.12 + 0.5 * f + lamps), out=tmp)
            v += tmp
    img *= np.float32(255.0)
    img += np.float32(0.5)
    np.clip(img, 0.0, 255.0, out=img)
    return img.astype(np.uint8)
