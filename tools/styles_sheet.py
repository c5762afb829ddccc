"""docs/styles.png: one ClearNoon view of each town, named, beside the label legend.

    python tools/styles_sheet.py data/cl/towns --out docs/styles.png

Each view is `simdata gallery`'s (the same traffic seed and ego pose); the legend lists the
classes that appear in the views, with their CARLA ids and colours.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np

from simdata import classes
from simdata.dataset import write_png
from simdata.dataset.gallery import render_gallery

FONT = cv2.FONT_HERSHEY_SIMPLEX


def _caption(image: np.ndarray, text: str) -> None:
    for colour, width in (((0, 0, 0), 4), ((255, 255, 255), 1)):
        cv2.putText(image, text, (8, 22), FONT, 0.6, colour, width, cv2.LINE_AA)


def _legend(ids: list[int], size: tuple[int, int]) -> np.ndarray:
    w, h = size
    out = np.full((h, w, 3), 30, np.uint8)
    rows = (len(ids) + 1) // 2
    step = min(26, (h - 10) // max(rows, 1))
    for k, cid in enumerate(ids):
        x, y = 12 + (k // rows) * (w // 2), 10 + (k % rows) * step
        cv2.rectangle(out, (x, y), (x + 16, y + 16), tuple(int(c) for c in classes.PALETTE[cid]), -1)
        name = f"{cid} {classes.CLASSES[cid].name}"
        cv2.putText(out, name, (x + 24, y + 13), FONT, 0.45, (230, 230, 230), 1, cv2.LINE_AA)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("towns", type=Path, help="a folder of towns built by `simdata towns`")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    parser.add_argument("--size", default="384x192", help="of each view, WxH")
    parser.add_argument("--seed", type=int, default=0, help="traffic and ego pose seed")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    towns = sorted(p for p in args.towns.iterdir() if (p / "town.json").is_file())
    views, seen = [], set()
    with tempfile.TemporaryDirectory() as tmp:
        for town in towns:
            (path,) = render_gallery(town, Path(tmp), size=(w, h), seed=args.seed, presets=["ClearNoon"])
            panel = iio.imread(path)
            rgb = np.ascontiguousarray(panel[:, :w])
            labels = panel[:, w : 2 * w].reshape(-1, 3)
            colours = {tuple(c) for c in np.unique(labels, axis=0)}
            seen |= {i for i, c in enumerate(classes.PALETTE) if tuple(c) in colours}
            info = json.loads((town / "town.json").read_text())
            _caption(rgb, f"{info['id']} {info['style']}")
            views.append(rgb)
    views.append(_legend(sorted(seen - {classes.ID["Unlabeled"]}), (w, h)))
    if len(views) % 2:
        views.append(np.zeros_like(views[0]))
    sheet = np.vstack([np.hstack(views[i : i + 2]) for i in range(0, len(views), 2)])
    write_png(args.out, sheet)
    print(f"{args.out}: {len(towns)} towns, {sheet.shape[1]}x{sheet.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
