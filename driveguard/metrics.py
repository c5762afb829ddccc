"""Image metrics (MSE, PSNR, SSIM per frame) and segmentation metrics from one confusion matrix."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from driveguard.losses import BLOCK, block_means, psnr, ssim
from simdata import classes

IGNORE = classes.ID["Unlabeled"]


def image_metrics(restored: np.ndarray, clean: np.ndarray) -> dict[str, float]:
    """MSE, PSNR, SSIM (the loss's settings) and colour kept (`colour_kept`) of two (H, W, 3)
    float images in [0, 1]."""
    if restored.shape != clean.shape:
        raise ValueError(f"shapes differ: {restored.shape} vs {clean.shape}")
    mse = float(np.mean((restored.astype(np.float64) - clean) ** 2))
    return {
        "mse": mse,
        "psnr": psnr(mse),
        "ssim": float(ssim(_tensor(restored), _tensor(clean))),
        "colour": colour_kept(restored, clean),
    }


def with_chroma(image: np.ndarray, source: np.ndarray) -> np.ndarray:
    """`image`'s luma (Y of YCrCb) with `source`'s chroma (Cr and Cb): (H, W, 3) float32 in
    [0, 1]. With the clean frame as source, what a restorer's output would segment to had it
    lost no colour."""
    if image.shape != source.shape:
        raise ValueError(f"shapes differ: {image.shape} vs {source.shape}")
    out = cv2.cvtColor(np.ascontiguousarray(image, dtype=np.float32), cv2.COLOR_RGB2YCrCb)
    out[..., 1:] = cv2.cvtColor(np.ascontiguousarray(source, dtype=np.float32), cv2.COLOR_RGB2YCrCb)[..., 1:]
    return np.clip(cv2.cvtColor(out, cv2.COLOR_YCrCb2RGB), 0.0, 1.0)


def _block_chroma(image: np.ndarray, block: int) -> torch.Tensor:
    """The mean colour of each block x block tile, less its grey (the mean of R, G, B)."""
    tiles = block_means(_tensor(image).double(), block)
    return tiles - tiles.mean(dim=1, keepdim=True)


def colour_kept(restored: np.ndarray, clean: np.ndarray, block: int = BLOCK) -> float:
    """How much of the clean frame's colour a restored frame keeps: the least-squares slope of
    its chroma (each block's mean colour less its grey) on the clean frame's. 1 keeps it, 0.8
    has greyed every colour by a fifth, above 1 over-saturates; a frame without colour gives 1."""
    x, y = _block_chroma(restored, block), _block_chroma(clean, block)
    spread = float(torch.sum(y * y))
    return float(torch.sum(x * y)) / spread if spread > 0 else 1.0


def _tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1), dtype=np.float32))[None]


@dataclass
class Confusion:
    """One confusion matrix accumulated over a whole split (the Cityscapes convention).

    Unlabeled pixels are ignored; the mean IoU is over the classes present in the ground truth.
    """

    n_classes: int = classes.N_CLASSES
    matrix: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.matrix is None:
            self.matrix = np.zeros((self.n_classes, self.n_classes), np.int64)

    def add(self, truth: np.ndarray, predicted: np.ndarray) -> None:
        """Count one frame: (H, W) integer class ids each."""
        if truth.shape != predicted.shape:
            raise ValueError(f"shapes differ: {truth.shape} vs {predicted.shape}")
        keep = truth != IGNORE
        t, p = truth[keep].astype(np.int64), predicted[keep].astype(np.int64)
        if t.size and (t.max() >= self.n_classes or p.max() >= self.n_classes):
            raise ValueError(f"class ids must be below {self.n_classes}")
        self.matrix += np.bincount(t * self.n_classes + p, minlength=self.n_classes**2).reshape(
            self.n_classes, self.n_classes
        )

    def pixel_accuracy(self) -> float:
        total = self.matrix.sum()
        return float(np.trace(self.matrix) / total) if total else float("nan")

    def iou(self) -> dict[int, float]:
        """IoU of every class present in the ground truth."""
        tp = np.diag(self.matrix).astype(np.float64)
        truth = self.matrix.sum(axis=1)
        union = truth + self.matrix.sum(axis=0) - tp
        return {c: float(tp[c] / union[c]) for c in range(self.n_classes) if truth[c] > 0}

    def mean_iou(self) -> float:
        values = list(self.iou().values())
        return float(np.mean(values)) if values else float("nan")


def relative_drop(value: float, clean: float) -> float:
    """How far below the clean figure `value` is, as a fraction of it (0.05 = 5% worse)."""
    return (clean - value) / clean if clean else float("nan")
