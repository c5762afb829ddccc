"""A frame's layers drawn side by side: RGB | colourised labels | depth (numpy and OpenCV only)."""

from __future__ import annotations

import cv2
import numpy as np

from simdata.classes import colorize


def depth_image(depth_m: np.ndarray, far_m: float = 120.0) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8: near bright, far dark, sky black."""
    scaled = np.clip(1.0 - np.log1p(depth_m) / np.log1p(far_m), 0.0, 1.0)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)[:, :, ::-1]
    rgb[depth_m == 0] = 0
    return rgb


def panel(rgb: np.ndarray, labels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """RGB | colourised labels | depth side by side."""
    return np.hstack([rgb, colorize(labels), depth_image(depth_m)])
