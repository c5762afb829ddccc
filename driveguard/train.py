"""Training a restorer: build model -> loop -> validate -> checkpoint, in one function.

Batches are drawn by step: step s of epoch e uses a permutation seeded by (seed, e), and
every sample's augmentation and attack is seeded by (seed, e, index), so a run resumed from
its checkpoint continues exactly as if it had never stopped.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

from driveguard.data import CityscapesFrames, Joined, RestorationFrames
from driveguard.losses import get_loss, psnr, ssim
from driveguard.models import MODELS, count_parameters, get_model

LAST, BEST, LOG = "last.pt", "best.pt", "log.csv"


@dataclass(frozen=True)
class TrainConfig:
    """A training run. Saved in every checkpoint."""

    data: str
    out: str
    model: str = "stae"
    loss: str = "ssim-mse"
    epochs: int = 10
    # stop after this many steps in all (0: run every epoch); for quick runs and tests
    max_steps: int = 0
    batch_size: int = 8
    # training crops (W, H); sides divisible by 16
    crop: tuple[int, int] = (256, 128)
    lr: float = 1e-4
    seed: int = 0
    # validation frames per level (evenly spaced over the val split)
    val_frames: int = 24
    device: str = "auto"
    # a Cityscapes folder to join with the towns for training (the paper's CARLA + Cityscapes)
    cityscapes: str | None = None

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; valid: {', '.join(MODELS)}")
        get_loss(self.loss)
        for name in ("epochs", "batch_size", "val_frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {self.max_steps}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")


def batch_indices(seed: int, step: int, steps_per_epoch: int, n: int, batch_size: int) -> np.ndarray:
    """The sample indices of `step`: a slice of its epoch's permutation, seeded by (seed, epoch)."""
    epoch, k = divmod(step, steps_per_epoch)
    order = np.random.default_rng([seed, epoch]).permutation(n)
    return order[k * batch_size : (k + 1) * batch_size]


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _batch(dataset: RestorationFrames, indices: np.ndarray, device: torch.device) -> dict[str, torch.Tensor]:
    samples = [dataset[int(i)] for i in indices]
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    memory = torch.channels_last if device.type == "cpu" else torch.contiguous_format
    return {k: v.to(device, memory_format=memory) if v.ndim == 4 else v.to(device) for k, v in batch.items()}


def _save(obj: dict[str, Any], path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)  # a crash mid-save never leaves a broken checkpoint


@torch.no_grad()
def validate(
    model, root: str, temporal: bool, device: torch.device, frames: int, seed: int
) -> dict[str, Any]:
    """MSE, PSNR and SSIM per level on the val split, for the model and a 3x3 median filter."""
    model.eval()
    out: dict[str, Any] = {}
    for level in range(5):
        data = RestorationFrames(root, "val", temporal=temporal, level=level, seed=seed + 999, limit=frames)
        sums = {"mse": 0.0, "ssim": 0.0, "median_mse": 0.0, "median_ssim": 0.0}
        n = 0
        for index in range(min(frames, len(data))):
            s = data[index]
            x = s["degraded"][None].to(device)
            y = s["clean"][None].to(device)
            restored = model(x, s["previous"][None].to(device) if temporal else None).clamp(0, 1)
            deg = (s["degraded"].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
            median = torch.from_numpy(cv2.medianBlur(deg, 3).transpose(2, 0, 1).astype(np.float32) / 255)[
                None
            ]
            sums["mse"] += float(torch.mean((restored - y) ** 2))
            sums["ssim"] += float(ssim(restored, y))
            sums["median_mse"] += float(torch.mean((median.to(device) - y) ** 2))
            sums["median_ssim"] += float(ssim(median.to(device), y))
            n += 1
        level_out = {k: v / n for k, v in sums.items()}
        level_out["psnr"] = psnr(level_out["mse"])
        level_out["median_psnr"] = psnr(level_out["median_mse"])
        out[str(level)] = level_out
    attacked = [out[str(k)] for k in range(1, 5)]
    out["mean_1_4"] = {k: float(np.mean([m[k] for m in attacked])) for k in attacked[0]}
    model.train()
    return out


def _distributed(device: torch.device) -> tuple[int, int]:
    """(rank, world size): under torchrun, join the process group (gloo on CPU, NCCL on GPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1
    import torch.distributed as dist  # noqa: PLC0415

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), world


def train(cfg: TrainConfig, *, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train (or continue) the run in cfg.out; returns the last validation metrics.

    Under `torchrun --nproc_per_node N` each rank trains on its own shard of every batch
    (DistributedDataParallel averages the gradients); rank 0 validates, logs and saves.
    """
    out = Path(cfg.out)
    device = pick_device(cfg.device)
    if device.type == "cuda" and "LOCAL_RANK" in os.environ:
        device = torch.device("cuda", int(os.environ["LOCAL_RANK"]))
    rank, world = _distributed(device)
    torch.manual_seed(cfg.seed)
    ckpt = None
    if resume:
        path = out / LAST
        if not path.is_file():
            raise FileNotFoundError(f"nothing to resume: {path} does not exist")
        ckpt = torch.load(path, map_location=device, weights_only=False)
        if ckpt["model_name"] != cfg.model:
            raise ValueError(
                f"{path} holds a {ckpt['model_name']} model, but this run asks for {cfg.model}; "
                f"use --model {ckpt['model_name']}, or another --out"
            )
        cfg = dataclasses.replace(
            TrainConfig(**{**ckpt["config"], "crop": tuple(ckpt["config"]["crop"])}),
            epochs=cfg.epochs,
            max_steps=cfg.max_steps,
            data=cfg.data,
            out=cfg.out,
        )
    elif (out / LAST).exists() and rank == 0:
        raise FileExistsError(
            f"{out} already holds a run; pass --resume to continue it, or choose another --out"
        )
    model = get_model(cfg.model).to(device)
    if device.type == "cpu":
        model = model.to(memory_format=torch.channels_last)
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    use_amp = device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    loss_fn = get_loss(cfg.loss)
    temporal = model.temporal
    data = RestorationFrames(cfg.data, "train", temporal=temporal, crop=cfg.crop, augment=True, seed=cfg.seed)
    if cfg.cityscapes:
        city = CityscapesFrames(
            cfg.cityscapes,
            "train",
            temporal=temporal,
            crop=cfg.crop,
            augment=True,
            seed=cfg.seed,
            size=data.size,
        )
        data = Joined([data, city])
    RestorationFrames(cfg.data, "val", temporal=temporal)  # fail now, not after the first epoch
    steps_per_epoch = max(1, len(data) // cfg.batch_size)
    total = cfg.epochs * steps_per_epoch
    if cfg.max_steps:
        total = min(total, cfg.max_steps)
    step, best = 0, math.inf
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        step, best = ckpt["step"], ckpt["best_val"]
    out.mkdir(parents=True, exist_ok=True)
    writer = _tensorboard(out) if rank == 0 else None
    metrics: dict[str, Any] = ckpt["metrics"] if ckpt is not None else {}
    bar = tqdm(
        total=total,
        initial=step,
        desc=f"{cfg.model}/{cfg.loss}",
        unit="step",
        disable=not progress or rank != 0,
    )
    model.train()
    started, images = time.perf_counter(), 0
    while step < total:
        epoch = step // steps_per_epoch
        data.set_epoch(epoch)
        chosen = batch_indices(cfg.seed, step, steps_per_epoch, len(data), cfg.batch_size)
        batch = _batch(data, chosen[rank::world], device)  # this rank's shard of the batch
        with torch.autocast(device.type, enabled=use_amp):
            restored = net(batch["degraded"], batch.get("previous"))
            loss = loss_fn(restored.float(), batch["clean"].float())
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(optimizer)
        scaler.update()
        step += 1
        images += len(chosen)
        bar.update(1)
        bar.set_postfix(loss=f"{loss.item():.4f}", img_s=f"{images / (time.perf_counter() - started):.1f}")
        end_of_epoch = step % steps_per_epoch == 0 or step == total
        row = {"step": step, "epoch": epoch, "loss": loss.item()}
        if end_of_epoch and rank == 0:
            metrics = validate(model, cfg.data, temporal, device, cfg.val_frames, cfg.seed)
            score = metrics["mean_1_4"]["mse"] + 0.1 * (1 - metrics["mean_1_4"]["ssim"])
            row.update(
                {f"val{lv}_{m}": metrics[str(lv)][m] for lv in range(5) for m in ("mse", "psnr", "ssim")}
            )
            state = {
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "model_name": cfg.model,
                "model_args": {"channels": list(model.channels)},
                "step": step,
                "epoch": epoch,
                "best_val": min(best, score),
                "config": asdict(cfg),
                "metrics": metrics,
                "parameters": count_parameters(model),
            }
            _save(state, out / LAST)
            if score < best:
                best = score
                _save(state, out / BEST)
        if rank == 0:
            _log(out / LOG, row)
        if writer is not None and rank == 0:
            for key, value in row.items():
                if key not in ("step", "epoch"):
                    writer.add_scalar(key, value, step)
    bar.close()
    if writer is not None:
        writer.close()
    metrics["images_per_s"] = images / max(time.perf_counter() - started, 1e-9)
    return metrics


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: PLC0415 - optional extra
    except ImportError:
        return None
    return SummaryWriter(str(out / "tb"))


def _log(path: Path, row: dict[str, Any]) -> None:
    fields = ["step", "epoch", "loss"] + [f"val{lv}_{m}" for lv in range(5) for m in ("mse", "psnr", "ssim")]
    _log_row(path, row, fields)


def _log_row(path: Path, row: dict[str, Any], fields: list[str]) -> None:
    """Append one row to a CSV log (header first when the file is new)."""
    new = not path.exists()
    with path.open("a", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        if new:
            w.writeheader()
        w.writerow(row)
