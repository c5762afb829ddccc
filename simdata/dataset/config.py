"""What `simdata record` and `simdata generate` make: their configs, saved with what they
write and the source of their command-line flags and defaults. Light to import: no SUMO,
no 3D world, no OpenGL."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from simdata.camera import Camera
from simdata.render.antialias import ANTIALIAS_MODES
from simdata.render.weather import PRESETS, DynamicWeather, WeatherParameters, preset
from simdata.town.recipe import get_style

# traffic runs this long before the first frame, so the streets are busy (the ego drives the
# last part of it; see simdata.world.kinds.EGO_WARMUP_S)
WARMUP_S = 120.0


@dataclass(frozen=True)
class RecordConfig:
    """What `simdata record` makes."""

    frames: int = 200
    fps: float = 10.0
    width: int = 512
    height: int = 256
    fov_deg: float = 90.0
    mount_height_m: float = 1.5
    # a preset name (ClearNoon, ...) or "dynamic"
    weather: str = "dynamic"
    # for dynamic weather: the preset it starts from (None: a phase drawn from the seed)
    weather_start: str | None = None
    seed: int = 0
    # traffic runs this long before the first frame, so the streets are busy
    warmup_s: float = WARMUP_S
    # how the colour pass is anti-aliased: fxaa | msaa | none (simdata.render.renderer); labels,
    # depth and instances are exact whichever
    antialias: str = "fxaa"

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        if self.fps > 100:
            raise ValueError(f"fps must be at most 100 (SUMO steps of 10 ms), got {self.fps}")
        if self.weather != "dynamic" and self.weather not in PRESETS:
            raise ValueError(
                f"unknown weather {self.weather!r}; use 'dynamic' or a preset: {', '.join(PRESETS)}"
            )
        if self.weather_start is not None and self.weather_start not in PRESETS:
            raise ValueError(
                f"unknown weather_start {self.weather_start!r}; use a preset: {', '.join(PRESETS)}"
            )
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.warmup_s < 0:
            raise ValueError(f"warmup_s must be >= 0, got {self.warmup_s}")
        if self.antialias not in ANTIALIAS_MODES:
            raise ValueError(f"antialias must be one of {', '.join(ANTIALIAS_MODES)}, got {self.antialias!r}")

    def camera(self) -> Camera:
        return Camera(self.width, self.height, fov_deg=self.fov_deg, mount_height_m=self.mount_height_m)

    def dynamic(self) -> DynamicWeather:
        start = preset(self.weather_start) if self.weather_start else None
        return DynamicWeather(seed=self.seed, start=start)

    def weather_at(self) -> Callable[[float], WeatherParameters]:
        if self.weather == "dynamic":
            return self.dynamic().at
        fixed = preset(self.weather)
        return lambda _t: fixed


@dataclass(frozen=True)
class GenerateConfig:
    """What `simdata generate` makes. Saved in info.json; a rerun must ask for the same."""

    towns: int
    episodes_per_town: int = 5
    frames_per_episode: int = 96
    fps: float = 10.0
    width: int = 512
    height: int = 256
    seed: int = 0
    # share of episodes whose weather changes as they run (the paper's CL data: ~80%)
    dynamic_fraction: float = 0.8
    warmup_s: float = WARMUP_S
    # town styles, cycled over the towns (empty: the five SUMO styles in order); a highway-env
    # style such as motorway or roundabout adds scenes of that kind
    styles: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.towns < 1:
            raise ValueError(f"towns must be >= 1, got {self.towns}")
        if self.episodes_per_town < 1:
            raise ValueError(f"episodes_per_town must be >= 1, got {self.episodes_per_town}")
        if self.frames_per_episode < 1:
            raise ValueError(f"frames_per_episode must be >= 1, got {self.frames_per_episode}")
        if not 0.0 <= self.dynamic_fraction <= 1.0:
            raise ValueError(f"dynamic_fraction must be in [0, 1], got {self.dynamic_fraction}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        for style in self.styles:
            get_style(style)  # an unknown style names the valid ones
        RecordConfig(
            frames=self.frames_per_episode,
            fps=self.fps,
            width=self.width,
            height=self.height,
            warmup_s=self.warmup_s,
        )  # validates the rest

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if self.styles:
            out["styles"] = list(self.styles)
        else:
            del out["styles"]  # the default, left out so older datasets still match
        return out
