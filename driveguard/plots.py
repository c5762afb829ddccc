"""Plots of the evaluation (the one module that imports matplotlib)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or wanted
import matplotlib.pyplot as plt

PANELS = (
    ("mse", "MSE (log scale)"),
    ("psnr", "PSNR [dB]"),
    ("ssim", "SSIM"),
    ("pixel_accuracy", "pixel accuracy"),
    ("miou", "mIoU"),
)


def _value(metrics: dict, key: str) -> float:
    """A point of the plot; unchanged frames (infinite PSNR) are left out of a PSNR point."""
    value = metrics[key]
    if key == "psnr" and metrics.get("unchanged_frames"):
        value = metrics.get("psnr_changed")
    if value is None or (key == "psnr" and value >= 100.0) or (key == "mse" and value <= 0):
        return float("nan")
    return value


def plot_levels(results: dict[str, dict[int, dict[str, float]]], levels, path: Path) -> None:
    """Each metric against the attack level, one line per method (the paper's Fig. of segmentation)."""
    fig, axes = plt.subplots(1, len(PANELS), figsize=(3.6 * len(PANELS), 3.4), constrained_layout=True)
    for ax, (key, title) in zip(axes, PANELS):
        for method, per_level in results.items():
            # the classic filters dashed, the trained models solid and thicker
            learned = "(" in method
            # a perfect frame has infinite PSNR (the table caps it at 100 dB): leave it out
            values = [_value(per_level[lv], key) for lv in levels]
            ax.plot(
                list(levels),
                values,
                marker="o",
                markersize=3,
                linewidth=2.0 if learned else 1.2,
                linestyle="-" if learned or method == "unguarded" else "--",
                label=method,
            )
        ax.set_title(title)
        if key == "mse":
            ax.set_yscale("log")
        ax.set_xlabel("attack level")
        ax.set_xticks(list(levels))
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=80)
    plt.close(fig)
