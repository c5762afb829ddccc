"""Training losses and image metrics: MSE, SSIM (pytorch-msssim) and the paper's SSIM-MSE."""

from __future__ import annotations

import math

import torch
from pytorch_msssim import ssim as _ssim
from torch.nn import functional as F

# The paper's SSIM: an 11-pixel Gaussian window with sigma 1.5, on images in [0, 1].
SSIM_WINDOW, SSIM_SIGMA, DATA_RANGE = 11, 1.5, 1.0
SSIM_WEIGHT = 0.1


def ssim(x: torch.Tensor, y: torch.Tensor, *, per_image: bool = False) -> torch.Tensor:
    """Mean SSIM of (B, 3, H, W) batches in [0, 1] (or one value per image)."""
    return _ssim(
        x, y, data_range=DATA_RANGE, win_size=SSIM_WINDOW, win_sigma=SSIM_SIGMA, size_average=not per_image
    )


def mse_loss(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return F.mse_loss(x, y)


def ssim_loss(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return 1.0 - ssim(x, y)


def ssim_mse_loss(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """L = 1 * MSE + 0.1 * (1 - SSIM)."""
    return F.mse_loss(x, y) + SSIM_WEIGHT * (1.0 - ssim(x, y))


LOSSES = {"mse": mse_loss, "ssim": ssim_loss, "ssim-mse": ssim_mse_loss}

# side of the tiles whose mean colours block_mse and driveguard.metrics.colour_kept compare
BLOCK = 8


def block_means(x: torch.Tensor, block: int = BLOCK) -> torch.Tensor:
    """(B, C, H, W) -> the mean of each `block` x `block` tile (a partial tile at the edges too)."""
    return F.avg_pool2d(x, block, ceil_mode=True)


def block_mse(x: torch.Tensor, y: torch.Tensor, block: int = BLOCK) -> torch.Tensor:
    """MSE between the means of `block` x `block` tiles: the colour and brightness of flat
    regions, which SSIM's luminance term hardly sees (0.99 for a mean of 0.7 against 0.8)."""
    return F.mse_loss(block_means(x, block), block_means(y, block))


def chroma_mse(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """MSE between the chroma of (B, 3, H, W) images: each pixel less its grey (mean of R, G, B)."""
    return F.mse_loss(x - x.mean(dim=1, keepdim=True), y - y.mean(dim=1, keepdim=True))


# side of the tiles and the grey added under each tile's grey in relative_chroma_mse
RELATIVE_BLOCK, RELATIVE_FLOOR = 4, 0.05


def relative_chroma_mse(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """MSE between the relative chroma of (B, 3, H, W) images: each 4x4 tile's mean colour less
    its grey, over that grey plus 0.05. A dim brown fence greyed by 3 of 255 is as large an
    error here as a bright wall greyed by 15: chroma_mse sees the dark regions' colour hardly
    at all, and there the restorer greys most."""

    def relative(t: torch.Tensor) -> torch.Tensor:
        tiles = block_means(t, RELATIVE_BLOCK)
        grey = tiles.mean(dim=1, keepdim=True)
        return (tiles - grey) / (grey + RELATIVE_FLOOR)

    return F.mse_loss(relative(x), relative(y))


# the terms a run may add to its loss, in get_loss's order: the TrainConfig field holding the
# weight, the term, and its name in a restorer's row ("STAE(SSIM-MSE + 8 chroma-MSE)")
TERMS = (
    ("block_mse", block_mse, "block-MSE"),
    ("chroma", chroma_mse, "chroma-MSE"),
    ("relative_chroma", relative_chroma_mse, "relative-chroma-MSE"),
)


def get_loss(name: str, block_weight: float = 0.0, chroma_weight: float = 0.0, relative_weight: float = 0.0):
    """The loss `name`, plus `block_weight` x block_mse, `chroma_weight` x chroma_mse and
    `relative_weight` x relative_chroma_mse where they are positive."""
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; valid: {', '.join(LOSSES)}")
    base = LOSSES[name]
    weights = (block_weight, chroma_weight, relative_weight)
    terms = [(w, term) for w, (_, term, _) in zip(weights, TERMS) if w > 0]
    if not terms:
        return base

    def loss(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return base(x, y) + sum(w * term(x, y) for w, term in terms)

    return loss


def clean_weighted(
    loss_fn, x: torch.Tensor, y: torch.Tensor, clean: torch.Tensor, weight: float
) -> torch.Tensor:
    """`loss_fn` over a batch in which each clean sample (`clean`, a (B,) bool mask) counts
    `weight` attacked ones: the weighted mean of its value on the clean and on the attacked
    samples. With weight 1, or a batch all of one kind, it is `loss_fn` on the whole batch."""
    if weight == 1.0:  # before counting, which waits for a GPU
        return loss_fn(x, y)
    n_clean = int(clean.sum())
    if n_clean in (0, len(clean)):
        return loss_fn(x, y)
    n_attacked = len(clean) - n_clean
    on_clean, on_attacked = loss_fn(x[clean], y[clean]), loss_fn(x[~clean], y[~clean])
    return (weight * n_clean * on_clean + n_attacked * on_attacked) / (weight * n_clean + n_attacked)


def psnr(mse: float) -> float:
    """PSNR [dB] of images in [0, 1] from their MSE."""
    return float("inf") if mse <= 0 else 10.0 * math.log10(DATA_RANGE**2 / mse)
