"""The classic baselines: median, bilateral and non-local-means filtering (OpenCV), and a
multi-frame non-local means that also draws on the previous frame (the classical STAE)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from driveguard.degrade import to_float, to_uint8


@dataclass(frozen=True)
class Median:
    ksize: int = 3

    def __call__(self, image: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        return to_float(cv2.medianBlur(to_uint8(image), self.ksize))


@dataclass(frozen=True)
class Bilateral:
    diameter: int = 9
    sigma_color: float = 75.0
    sigma_space: float = 75.0

    def __call__(self, image: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        image = to_uint8(image)
        return to_float(cv2.bilateralFilter(image, self.diameter, self.sigma_color, self.sigma_space))


@dataclass(frozen=True)
class NLM:
    h: float = 10.0
    template: int = 7
    search: int = 21

    def __call__(self, image: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        return to_float(
            cv2.fastNlMeansDenoisingColored(to_uint8(image), None, self.h, self.h, self.template, self.search)
        )


@dataclass(frozen=True)
class MultiFrameNLM:
    """Non-local means over (previous, current): patches are also searched in the previous frame.

    OpenCV's temporal window is centred and odd, so the previous frame stands on both sides
    of the current one: (previous, current, previous) with a window of 3.
    """

    h: float = 10.0
    template: int = 7
    search: int = 21

    def __call__(self, image: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        if previous is None:
            raise ValueError("multi-frame NLM needs the previous frame")
        prev = to_uint8(previous)
        frames = [prev, to_uint8(image), prev]
        out = cv2.fastNlMeansDenoisingColoredMulti(
            frames, 1, 3, None, self.h, self.h, self.template, self.search
        )
        return to_float(out)


FILTERS = {"median": Median, "bilateral": Bilateral, "nlm": NLM, "nlm-multi": MultiFrameNLM}
# parameter grids searched on the val town (never the test town) by `choose_parameters`
GRIDS = {
    "median": [{"ksize": k} for k in (3, 5)],
    "bilateral": [{"diameter": d, "sigma_color": s, "sigma_space": s} for d in (5, 9) for s in (50.0, 100.0)],
    # the attacks reach sigma 0.4 (100 of 255): NLM needs filter strengths of that order
    "nlm": [{"h": h} for h in (10.0, 25.0, 50.0)],
    "nlm-multi": [{"h": h} for h in (10.0, 25.0, 50.0)],
}


def filter_names(names: Sequence[str] | None = None) -> tuple[str, ...]:
    """The filters named, each once and in order (None: all of FILTERS); ValueError names any
    that does not exist, with the ones that do."""
    wanted = tuple(dict.fromkeys(FILTERS if names is None else names))
    unknown = [name for name in wanted if name not in FILTERS]
    if unknown or not wanted:
        raise ValueError(
            f"filters {', '.join(map(repr, unknown)) or '(none)'}: name one or more of {', '.join(FILTERS)}"
        )
    return wanted


def get_filter(name: str, **params):
    if name not in FILTERS:
        raise ValueError(f"unknown filter {name!r}; valid: {', '.join(FILTERS)}")
    return FILTERS[name](**params)


def choose_parameters(name: str, samples: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]) -> dict:
    """The grid entry with the lowest mean MSE on (degraded, clean, previous degraded) val samples."""
    if name not in GRIDS:
        raise ValueError(f"unknown filter {name!r}; valid: {', '.join(GRIDS)}")
    best, best_mse = None, np.inf
    for params in GRIDS[name]:
        f = get_filter(name, **params)
        mse = float(np.mean([np.mean((f(d, p) - c) ** 2) for d, c, p in samples]))
        if mse < best_mse:
            best, best_mse = params, mse
    return best
