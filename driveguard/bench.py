"""`driveguard bench`: restoration frames/s at 512x256 for every model, batch 1 and 8, beside the filters."""

from __future__ import annotations

import json
import statistics
import time

import cv2
import numpy as np
import torch

from driveguard.models import MODELS, get_model


def _time(fn, repeats: int) -> float:
    for _ in range(3):  # warm-up (thread pools, allocator)
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@torch.no_grad()
def run_bench(width: int = 512, height: int = 256, repeats: int = 5) -> dict:
    result: dict = {"size": f"{width}x{height}", "threads": torch.get_num_threads(), "frames_per_s": {}}
    for name in MODELS:
        model = get_model(name).eval().to(memory_format=torch.channels_last)
        for batch in (1, 8):
            x = torch.rand(batch, 3, height, width).to(memory_format=torch.channels_last)
            prev = x if model.temporal else None
            seconds = _time(lambda m=model, x=x, p=prev: m(x, p), repeats)
            result["frames_per_s"][f"{name} b{batch}"] = round(batch / seconds, 1)
    img = (np.random.default_rng(0).random((height, width, 3)) * 255).astype(np.uint8)
    result["frames_per_s"]["median 3x3"] = round(1 / _time(lambda: cv2.medianBlur(img, 3), repeats * 4), 1)
    result["frames_per_s"]["bilateral d=9"] = round(
        1 / _time(lambda: cv2.bilateralFilter(img, 9, 75, 75), repeats * 4), 1
    )
    return result


def format_report(result: dict) -> str:
    lines = [f"driveguard bench {result['size']}, {result['threads']} threads"]
    lines += [f"  {k:14s} {v:8.1f} frames/s" for k, v in result["frames_per_s"].items()]
    lines.append(json.dumps(result, sort_keys=True))
    return "\n".join(lines)
