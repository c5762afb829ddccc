"""`driveguard calibrate`: which reading of the paper's attack table matches its own filter rows.

The paper gives sigma^2 without a unit and draws its noises "stochastically". Its Table 2
has two rows that depend on the attacks alone: the median filter (PSNR 28.16 dB, SSIM
0.748) and the bilateral filter (25.35 dB, 0.488), averaged over its noise levels. Each
candidate profile here attacks the val town's frames at every level; both filters, with
their parameters chosen on val as `driveguard eval` chooses them, restore the frames; and
the candidate's distance to the paper is the sum of the four relative errors. The paper
does not say whether its average includes level 0, so both averages are reported and
ranked.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict
from typing import Any

import numpy as np
from tqdm import tqdm

from driveguard import seeds
from driveguard.data import RestorationFrames
from driveguard.degrade import LEVELS, Profile
from driveguard.evaluate import PAPER_TABLE2, _image
from driveguard.filters import choose_parameters, get_filter
from driveguard.metrics import image_metrics

FILTERS = ("median", "bilateral")
TARGET = {f: {"psnr": PAPER_TABLE2[f][1], "ssim": PAPER_TABLE2[f][2]} for f in FILTERS}
AVERAGES = {"levels 1-4": LEVELS[1:], "levels 0-4": LEVELS}

# the readings searched: sigma^2's unit, how noises are drawn, how strong each is, and
# how often and how large the artifacts are
UNITS = {"1/100": 1e-2, "1/1000": 1e-3, "1/10000": 1e-4, "1/255^2": 1 / 255**2}
ARTIFACT_SIZES = {
    "full": {"line_length": (1.0, 1.0), "line_width": (1, 3), "blank_size": (0.03, 0.1)},
    "short": {"line_length": (0.05, 0.5), "line_width": (1, 2), "blank_size": (0.02, 0.05)},
}


def candidates() -> list[Profile]:
    """Every reading searched, named after its settings."""
    out = []
    for (unit, value), combine, strength, (size, geometry), artifact_p in itertools.product(
        UNITS.items(), ("one", "any"), ("fixed", "upto"), ARTIFACT_SIZES.items(), (1.0, 0.5)
    ):
        name = f"var=s2*{unit} {combine} {strength} {size} p_art={artifact_p:g}"
        out.append(
            Profile(
                name,
                variance_unit=value,
                combine=combine,
                strength=strength,
                artifact_p=artifact_p,
                **geometry,
            )
        )
    return out


def distance(scores: dict[str, dict[str, float]]) -> float:
    """Sum of relative errors of median and bilateral PSNR and SSIM against the paper."""
    return sum(abs(scores[f][m] - TARGET[f][m]) / TARGET[f][m] for f in FILTERS for m in ("psnr", "ssim"))


def filter_scores(data: str, profile: Profile, *, frames: int = 16, seed: int = 0) -> dict[str, Any]:
    """Median and bilateral PSNR and SSIM on val frames attacked by `profile`, per level."""
    tune = RestorationFrames(
        data, "val", level=2, seed=seeds.offset(seed, seeds.VAL_ATTACKS), limit=6, attacks=profile
    )
    samples = [
        (_image(s["degraded"]), _image(s["clean"]), None) for s in (tune[i] for i in range(min(6, len(tune))))
    ]
    params = {f: choose_parameters(f, samples) for f in FILTERS}
    filters = {f: get_filter(f, **params[f]) for f in FILTERS}
    per_level: dict[int, dict[str, dict[str, float]]] = {}
    for level in LEVELS:
        val = RestorationFrames(data, "val", level=level, seed=seed, limit=frames, attacks=profile)
        n = min(frames, len(val))
        sums = {f: {"psnr": 0.0, "ssim": 0.0} for f in (*FILTERS, "attacked")}
        for index in range(n):
            s = val[index]
            degraded, clean = _image(s["degraded"]), _image(s["clean"])
            outputs = {"attacked": degraded, **{f: fn(degraded) for f, fn in filters.items()}}
            for name, img in outputs.items():
                m = image_metrics(img, clean)
                sums[name]["psnr"] += min(m["psnr"], 100.0)
                sums[name]["ssim"] += m["ssim"]
        per_level[level] = {name: {k: v / n for k, v in d.items()} for name, d in sums.items()}
    averages = {
        label: {
            name: {k: float(np.mean([per_level[lv][name][k] for lv in levels])) for k in ("psnr", "ssim")}
            for name in (*FILTERS, "attacked")
        }
        for label, levels in AVERAGES.items()
    }
    return {
        "profile": asdict(profile),
        "filter_parameters": params,
        "per_level": per_level,
        "averages": averages,
        "distance": {label: distance(avg) for label, avg in averages.items()},
    }


def calibrate(data: str, profiles: list[Profile] | None = None, *, frames: int = 16, progress: bool = True):
    """filter_scores of every candidate, best first by the levels 1-4 average."""
    profiles = candidates() if profiles is None else profiles
    rows = [
        filter_scores(data, p, frames=frames)
        for p in tqdm(profiles, disable=None if progress else True, unit="profile")
    ]
    return sorted(rows, key=lambda r: r["distance"]["levels 1-4"])


def format_table(rows: list[dict[str, Any]], average: str = "levels 1-4", top: int | None = None) -> str:
    """A markdown table of candidates, ranked by their distance over `average`."""
    ranked = sorted(rows, key=lambda r: r["distance"][average])[:top]
    lines = [
        f"| rank | reading | median PSNR | median SSIM | bilateral PSNR | bilateral SSIM "
        f"| attacked PSNR (levels 1-4) | distance ({average}) |",
        "|---|---|---|---|---|---|---|---|",
        f"| | the paper | {TARGET['median']['psnr']:.2f} | {TARGET['median']['ssim']:.3f} "
        f"| {TARGET['bilateral']['psnr']:.2f} | {TARGET['bilateral']['ssim']:.3f} | | |",
    ]
    for k, r in enumerate(ranked, 1):
        a = r["averages"][average]
        lines.append(
            f"| {k} | {r['profile']['name']} | {a['median']['psnr']:.2f} | {a['median']['ssim']:.3f} "
            f"| {a['bilateral']['psnr']:.2f} | {a['bilateral']['ssim']:.3f} "
            f"| {r['averages']['levels 1-4']['attacked']['psnr']:.2f} "
            f"| {r['distance'][average]:.3f} |"
        )
    return "\n".join(lines) + "\n"
