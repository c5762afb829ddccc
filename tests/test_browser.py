"""The dataset page in a real browser: headless Chromium plays every video and decodes every image.

Slow and opt-in (`make test-all` installs Chromium and Playwright first)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from simdata.dataset.generate import GenerateConfig, generate
from simdata.dataset.view import view

pytestmark = pytest.mark.slow
CHECK = Path(__file__).resolve().parents[1] / "tools" / "check_page.py"


def _check(page: Path, *extra: str) -> tuple[int, dict]:
    proc = subprocess.run(
        [sys.executable, str(CHECK), str(page), "--json", *extra], capture_output=True, text=True
    )
    assert proc.stdout, proc.stderr
    return proc.returncode, json.loads(proc.stdout)


def test_every_video_on_the_page_plays_and_every_image_decodes(towns_dir, tmp_path):
    out = tmp_path / "ds"
    for town in ("town01", "town02"):
        shutil.copytree(towns_dir / town, out / "towns" / town)
    cfg = GenerateConfig(
        towns=2, episodes_per_town=2, frames_per_episode=12, width=128, height=64, warmup_s=10
    )
    generate(cfg, out, workers=2)
    page = view(out)["page"]
    code, seen = _check(page, "--screenshot", str(tmp_path / "page.png"))
    assert code == 0 and seen["ok"], seen
    assert len(seen["videos"]) == 4  # one per episode
    for video in seen["videos"]:
        assert video["time"] > 0 and (video["width"], video["height"]) == (3 * 128, 64)
    assert seen["images"] >= 2 and not seen["broken"]  # the town maps
    shot = cv2.imread(str(tmp_path / "page.png"))
    assert shot is not None and shot.shape[:2] == (900, 1400)


def test_the_check_fails_on_a_video_browsers_cannot_play(tmp_path):
    """The MPEG-4 part 2 files the page used to link: Chromium refuses them, and the check says so."""
    writer = cv2.VideoWriter(str(tmp_path / "old.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (64, 32))
    for k in range(10):
        writer.write(np.full((32, 64, 3), 20 * k, np.uint8))
    writer.release()
    (tmp_path / "index.html").write_text("<video src='old.mp4'></video><img src='gone.png' alt='gone'>")
    code, seen = _check(tmp_path / "index.html")
    assert code == 1 and not seen["ok"]
    assert seen["videos"][0]["error"] and seen["videos"][0]["time"] == 0
    assert seen["broken"] == ["gone"]
