"""docs/highway.png: highway-env's highway, merge, roundabout and intersection scenes through
simdata's 3D camera, RGB beside labels, one row a scene.

    python tools/highway_sheet.py --out docs/highway.png

Each row is `simdata/Highway3D-v0` after `--steps` idle steps from reset with seed 0.
"""

from __future__ import annotations

import argparse

import numpy as np

from simdata import classes
from simdata.dataset import write_png
from simdata.envs import Highway3DEnv

SCENES = ("highway", "merge", "roundabout", "intersection")
IDLE = 1  # highway-env's DiscreteMetaAction: keep lane and speed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument("--size", default="320x160", help="of each view (WxH)")
    parser.add_argument("--steps", type=int, default=3, help="idle steps after reset, so traffic is in view")
    args = parser.parse_args()
    rows = []
    for scene in SCENES:
        env = Highway3DEnv(scene, size=args.size)
        obs, _ = env.reset(seed=0)
        for _ in range(args.steps):
            obs, *_ = env.step(IDLE)
        env.close()
        labels = classes.PALETTE[obs["labels"]].astype(np.uint8)
        rows.append(np.concatenate([obs["rgb"], labels], axis=1))
        print(scene, "done")
    sheet = np.concatenate(rows, axis=0)
    write_png(args.out, sheet)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")


if __name__ == "__main__":
    main()
