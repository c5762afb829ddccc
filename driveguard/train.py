"""Training a restorer: build model -> loop -> validate -> checkpoint, in one function.

Batches are drawn by step: step s of epoch e uses a permutation seeded by (seed, e), and
every sample's augmentation and attack is seeded by (seed, e, index), so a run resumed from
its checkpoint continues exactly as if it had never stopped. Samples are made ahead of the
step in worker processes (`workers`), or by threads in this process while the step waits
for them; that changes when they are made, never what they are. The learning rate is a
pure function of the step (warm-up, then a cosine to 1% of the peak; or the paper's
constant 1e-4), so a resumed run needs no scheduler state.

A run may end with a finish (`finish_epochs`): steps of whole frames instead of crops, under
a second cosine, with every BatchNorm normalising by its running statistics as it will at
inference; the model then learns the frames it will be given, normalised as they will be.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Collection
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from driveguard import checkpoint, seeds
from driveguard.checkpoint import LAST
from driveguard.config import TrainConfig
from driveguard.data import Augment, CityscapesFrames, Joined, RestorationFrames
from driveguard.degrade import CLEAN_SHARE, DEFAULT_PROFILE
from driveguard.filters import get_filter
from driveguard.loop import (
    Plan,
    batch_indices,
    cosine_lr,
    fit,
    norms_from_batches,
    open_run,
    pick_device,
    resumed_config,
)
from driveguard.losses import SSIM_WEIGHT, TERMS, clean_weighted, get_loss, psnr, ssim
from driveguard.models import CHANNELS, MODELS, count_parameters, get_model


def learning_rate(cfg: TrainConfig, step: int, total: int, crop_steps: int | None = None) -> float:
    """The learning rate of `step` of `total`, of which the first `crop_steps` (default: all)
    are on crops and the rest the whole-frame finish, under its own cosine from
    cfg.finish_lr: a pure function, so resuming needs no state."""
    crop_steps = total if crop_steps is None else crop_steps
    if step >= crop_steps:
        return cosine_lr(cfg.finish_lr, 0.0, step - crop_steps, total - crop_steps)
    return cfg.lr if cfg.schedule == "paper" else cosine_lr(cfg.lr, cfg.warmup, step, crop_steps)


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AMX or AVX512-BF16), where bf16 autocast pays."""
    try:
        flags = Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype for `precision` on `device`, or None for plain fp32.

    auto is fp16 on CUDA, bf16 on a CPU with native bf16 (1.15x the images/s of fp32 for
    STAE on 2 cores, at the same val PSNR after 2 epochs), else fp32."""
    if precision == "bf16":
        return torch.bfloat16
    if precision == "auto" and device.type == "cuda":
        return torch.float16
    if precision == "auto" and cpu_has_bf16():
        return torch.bfloat16
    return None


class StepSampler(torch.utils.data.Sampler):
    """The batches of steps start..total-1, as (epoch, index, whole frame) keys; this rank's
    shard of each. From step `finish_from` on (the whole-frame finish), a batch holds
    `finish_batch_size` whole frames."""

    def __init__(
        self,
        seed,
        start,
        total,
        steps_per_epoch,
        n,
        batch_size,
        rank=0,
        world=1,
        finish_from=None,
        finish_batch_size=None,
    ) -> None:
        self.args = (seed, steps_per_epoch, n, batch_size)
        self.start, self.total, self.rank, self.world = start, total, rank, world
        self.finish_from = total if finish_from is None else finish_from
        self.finish_batch_size = finish_batch_size or batch_size

    def __len__(self) -> int:
        return self.total - self.start

    def __iter__(self):
        seed, steps_per_epoch, n, batch_size = self.args
        for step in range(self.start, self.total):
            whole = step >= self.finish_from
            size = self.finish_batch_size if whole else batch_size
            chosen = batch_indices(seed, step, steps_per_epoch, n, size)[self.rank :: self.world]
            yield [(step // steps_per_epoch, int(i), whole) for i in chosen]


class _ByEpoch(torch.utils.data.Dataset):
    """A dataset with set_epoch, indexed by (epoch, index, whole frame): each worker's copy
    keeps in step. A whole-frame sample is the frame's own size, zoomed in and turned as a
    crop is. A batch's samples are made by `threads` threads at once (OpenCV and numpy let
    go of the GIL in what costs), each from its own generator: the same bytes as one by one."""

    def __init__(self, data, threads: int = 1) -> None:
        self.data, self.threads = data, threads
        self._pool: ThreadPoolExecutor | None = None

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, key):
        epoch, index, whole = key
        if self.data.epoch != epoch:
            self.data.set_epoch(epoch)
        return self.data.sample(index, whole)

    def __getitems__(self, keys: list) -> list:
        """The samples of one batch (DataLoader calls this when it is defined)."""
        if self.threads < 2 or len(keys) < 2:
            return [self[key] for key in keys]
        (epoch,) = {key[0] for key in keys}  # a batch is of one epoch: set it before the threads start
        if self.data.epoch != epoch:
            self.data.set_epoch(epoch)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="samples")
        return list(self._pool.map(lambda key: self.data.sample(key[1], key[2]), keys))

    def __getstate__(self) -> dict:  # a worker process gets the data, not the threads
        return {**self.__dict__, "_pool": None}


def _worker_init(_: int) -> None:
    cv2.setNumThreads(1)  # the training process has the cores; a worker makes samples on one


def step_batches(data, sampler: StepSampler, workers: int, threads: int | None = None):
    """The training batches, made `workers` processes ahead (0: in this process, by `threads`
    threads, by default as many as torch computes with, while the step waits), in step order.

    Workers are spawned, not forked: OpenCV's thread pool does not survive a fork (a forked
    worker hangs in its first OpenCV call once the parent has used one).
    """
    return torch.utils.data.DataLoader(
        _ByEpoch(data, threads=threads or (1 if workers else torch.get_num_threads())),
        batch_sampler=sampler,
        num_workers=workers,
        prefetch_factor=2 if workers else None,
        worker_init_fn=_worker_init if workers else None,
        multiprocessing_context="spawn" if workers else None,
    )


def config_from_checkpoint(ckpt: dict[str, Any]) -> TrainConfig:
    """The TrainConfig a checkpoint was trained with. Checkpoints from before attack profiles
    and schedules were trained under the `strong` attacks at the paper's constant rate, those
    from before `stem` with a 3-channel first layer, and those from before `clean` with 1
    clean sample in 4."""
    saved = {
        "attacks": "strong",
        "schedule": "paper",
        "stem": 1,
        "clean": CLEAN_SHARE,
        "saturation": Augment.saturation,
        "hue": Augment.hue_deg,
        "chroma": 0.0,
        "relative_chroma": 0.0,
        "clean_weight": 1.0,
        **ckpt["config"],
    }
    saved["crop"], saved["saturation"] = tuple(saved["crop"]), tuple(saved["saturation"])
    # runs from before `channels` was a setting: their model's own widths
    saved.setdefault("channels", tuple(model_args(ckpt).get("channels", CHANNELS)))
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in saved.items() if k in known})


def memory_format(device: torch.device) -> torch.memory_format:
    """Where the restorers' tensors live: channels-last on the CPU (its convolutions are faster
    so), contiguous elsewhere."""
    return torch.channels_last if device.type == "cpu" else torch.contiguous_format


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    memory = memory_format(device)
    return {k: v.to(device, memory_format=memory) if v.ndim == 4 else v.to(device) for k, v in batch.items()}


def train_step(
    net,
    batch,
    optimizer,
    scaler,
    loss_fn,
    amp_dtype: torch.dtype | None,
    lr: float,
    clean_weight: float = 1.0,
):
    """One optimisation step on a batch already on the device, a clean sample's loss counting
    `clean_weight` attacked ones' (driveguard.losses.clean_weighted); returns the loss."""
    for group in optimizer.param_groups:
        group["lr"] = lr
    with torch.autocast(batch["clean"].device.type, dtype=amp_dtype, enabled=amp_dtype is not None):
        restored = net(batch["degraded"], batch.get("previous"))
    loss = clean_weighted(
        loss_fn, restored.float(), batch["clean"].float(), batch["level"] == 0, clean_weight
    )
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    scaler.step(optimizer)
    scaler.update()
    return loss


MEDIAN_3 = get_filter("median", ksize=3)  # validation's baseline


class ValidationFrames:
    """The val split's samples at each level, made once for a run, and the 3x3 median's figures
    on them. Every validation draws the same seeded samples, so only the model's figures change
    from epoch to epoch: the frames are decoded and attacked, and the median filtered, once
    (about 4.7 MB a sample of STAE at 512x256, 0.6 GB for 24 frames at 5 levels)."""

    def __init__(
        self, root: str, temporal: bool, frames: int, seed: int, attacks: str = DEFAULT_PROFILE
    ) -> None:
        self.temporal = temporal
        self.samples: dict[int, list[dict[str, torch.Tensor]]] = {}
        self.median: dict[int, dict[str, float]] = {}
        for level in range(5):
            data = RestorationFrames(
                root,
                "val",
                temporal=temporal,
                level=level,
                seed=seeds.offset(seed, seeds.TRAIN_VALIDATION),
                limit=frames,
                attacks=attacks,
            )
            samples = [data[index] for index in range(min(frames, len(data)))]
            mse = ssim_sum = 0.0
            for sample in samples:
                filtered = MEDIAN_3(sample["degraded"].numpy().transpose(1, 2, 0))
                median = torch.from_numpy(filtered.transpose(2, 0, 1).copy())[None]
                y = sample["clean"][None]
                mse += float(torch.mean((median - y) ** 2))
                ssim_sum += float(ssim(median, y))
            self.samples[level] = samples
            self.median[level] = {"median_mse": mse / len(samples), "median_ssim": ssim_sum / len(samples)}


@torch.no_grad()
def validate(model, frames: ValidationFrames, device: torch.device) -> dict[str, Any]:
    """MSE, PSNR and SSIM per level on the val split, for the model and a 3x3 median filter."""
    model.eval()
    out: dict[str, Any] = {}
    for level, samples in frames.samples.items():
        mse = ssim_sum = 0.0
        for s in samples:
            x = s["degraded"][None].to(device)
            y = s["clean"][None].to(device)
            restored = model(x, s["previous"][None].to(device) if frames.temporal else None).clamp(0, 1)
            mse += float(torch.mean((restored - y) ** 2))
            ssim_sum += float(ssim(restored, y))
        level_out = {"mse": mse / len(samples), "ssim": ssim_sum / len(samples), **frames.median[level]}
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
    import torch.distributed as dist  # noqa: PLC0415 - only under torchrun

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), world


VAL_COLUMNS = [(lv, m) for lv in range(5) for m in ("mse", "psnr", "ssim")]  # val<level>_<metric>
LOG_FIELDS = ["step", "epoch", "loss", "lr"] + [f"val{lv}_{m}" for lv, m in VAL_COLUMNS]


class _Restorer:
    """A restorer in the training loop (driveguard.loop): one step, validation, checkpoints."""

    def __init__(
        self, cfg: TrainConfig, net, model, optimizer, scaler, amp_dtype, device, finish_from: int
    ) -> None:
        self.cfg, self.net, self.model, self.optimizer = cfg, net, model, optimizer
        self.scaler, self.amp_dtype, self.device = scaler, amp_dtype, device
        self.loss_fn = get_loss(cfg.loss, *(getattr(cfg, field) for field, _, _ in TERMS))
        self.val: ValidationFrames | None = None
        self.finish_from = finish_from

    def step(self, batch, step: int, lr: float) -> tuple[torch.Tensor, int]:
        batch = to_device(batch, self.device)
        # the finish normalises by the running statistics, as inference does: a batch of 2
        # whole frames, both clean or both attacked, is too few to normalise by (val PSNR at
        # level 0 fell from 34.1 to 27.6-31.5 dB when it did, docs/results.md)
        norms_from_batches(self.model, step < self.finish_from)
        loss = train_step(
            self.net,
            batch,
            self.optimizer,
            self.scaler,
            self.loss_fn,
            self.amp_dtype,
            lr,
            self.cfg.clean_weight,
        )
        return loss, len(batch["clean"])

    def evaluate(self, step: int, epoch: int) -> tuple[float, dict[str, Any], dict[str, Any]]:
        cfg = self.cfg
        if self.val is None:  # at the first validation, not at start-up (a resumed finished run has none)
            self.val = ValidationFrames(cfg.data, self.model.temporal, cfg.val_frames, cfg.seed, cfg.attacks)
        metrics = validate(self.model, self.val, self.device)
        # scored as the SSIM-MSE loss scores
        score = metrics["mean_1_4"]["mse"] + SSIM_WEIGHT * (1 - metrics["mean_1_4"]["ssim"])
        columns = {f"val{lv}_{m}": metrics[str(lv)][m] for lv, m in VAL_COLUMNS}
        return score, metrics, columns

    def state(self, step: int, epoch: int, best: float, metrics: dict[str, Any]) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "model_name": self.cfg.model,
            "model_args": {"channels": list(self.model.channels), "stem": self.model.stem},
            "step": step,
            "epoch": epoch,
            "best_val": best,
            "config": asdict(self.cfg),
            "metrics": metrics,
            "parameters": count_parameters(self.model),
        }


# what `driveguard train --resume` takes from the command line: how long, where, how fast,
# and the finish (a finished run given one goes on with it; how long and the finish only where
# it names them: loop.PLANNED); the rest is the run's own
RESUME_MAY_CHANGE = (
    "epochs",
    "max_steps",
    "data",
    "out",
    "device",
    "workers",
    "precision",
    "finish_epochs",
    "finish_batch_size",
    "finish_lr",
)


def train(
    cfg: TrainConfig, *, resume: bool = False, progress: bool = True, named: Collection[str] | None = None
) -> dict[str, Any]:
    """Train (or continue) the run in cfg.out; returns the last validation metrics.

    Under `torchrun --nproc_per_node N` each rank trains on its own shard of every batch
    (DistributedDataParallel averages the gradients); rank 0 validates, logs and saves.
    `named`: the flags the command line gave, for a resumed run (loop.resumed_config).
    """
    out = Path(cfg.out)
    device = pick_device(cfg.device)
    if device.type == "cuda" and "LOCAL_RANK" in os.environ:
        device = torch.device("cuda", int(os.environ["LOCAL_RANK"]))
    rank, world = _distributed(device)
    torch.manual_seed(cfg.seed)
    ckpt = open_run(out, resume, device) if resume or rank == 0 else None
    if ckpt is not None:
        if ckpt["model_name"] != cfg.model:
            raise ValueError(
                f"{out / LAST} holds a {ckpt['model_name']} model, but this run asks for {cfg.model}; "
                f"use --model {ckpt['model_name']}, or another --out"
            )
        cfg = resumed_config(config_from_checkpoint(ckpt), cfg, RESUME_MAY_CHANGE, named)
    built_with = model_args(ckpt) if ckpt else {"stem": cfg.stem, "channels": cfg.channels}
    model = get_model(cfg.model, **built_with).to(device, memory_format=memory_format(device))
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    amp_dtype = autocast_dtype(cfg.precision, device)
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    temporal = model.temporal
    sampling = dict(
        temporal=temporal,
        crop=cfg.crop,
        augment=True,
        seed=cfg.seed,
        attacks=cfg.attacks,
        clean=cfg.clean,
        aug=Augment(saturation=cfg.saturation, hue_deg=cfg.hue),
    )
    data = RestorationFrames(cfg.data, "train", cache=True, **sampling)
    if cfg.finish_epochs and (data.size[0] % 16 or data.size[1] % 16):
        raise ValueError(
            f"the whole-frame finish needs frames with sides divisible by 16, and these are "
            f"{data.size[0]}x{data.size[1]}; pass --finish-epochs 0"
        )
    if cfg.cityscapes:
        data = Joined([data, CityscapesFrames(cfg.cityscapes, "train", size=data.size, **sampling)])
    RestorationFrames(cfg.data, "val", temporal=temporal)  # fail now, not after the first epoch
    steps_per_epoch = max(1, len(data) // cfg.batch_size)
    total = (cfg.epochs + cfg.finish_epochs) * steps_per_epoch
    if cfg.max_steps:
        total = min(total, cfg.max_steps)
    crop_steps = min(cfg.epochs * steps_per_epoch, total)  # then the whole-frame finish
    step, best = 0, None
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        step, best = ckpt["step"], ckpt["best_val"]
    plan = Plan(
        out,
        total=total,
        steps_per_epoch=steps_per_epoch,
        lr=lambda i: learning_rate(cfg, i, total, crop_steps),
        desc=f"{cfg.model}/{cfg.loss}",
        log_fields=LOG_FIELDS,
        start=step,
        best=best,
        rank=rank,
        world=world,
        tensorboard=True,
        progress=progress,
        metrics=ckpt["metrics"] if ckpt is not None else {},
    )
    with checkpoint.run_folder(out):
        model.train()
        sampler = StepSampler(
            cfg.seed,
            step,
            total,
            steps_per_epoch,
            len(data),
            cfg.batch_size,
            rank,
            world,
            finish_from=crop_steps,
            finish_batch_size=cfg.finish_batch_size,
        )
        trainer = _Restorer(cfg, net, model, optimizer, scaler, amp_dtype, device, crop_steps)
        return fit(trainer, plan, step_batches(data, sampler, cfg.workers))  # this rank's shard of each batch


LOSS_NAMES = {"mse": "MSE", "ssim": "SSIM", "ssim-mse": "SSIM-MSE"}


def model_args(ckpt: dict[str, Any]) -> dict[str, Any]:
    """The model's build arguments in a checkpoint; one saved before `stem` existed had 1."""
    return {"stem": 1, **ckpt.get("model_args", {})}


def load_restorer(run: Path, device: torch.device | str = "cpu"):
    """(name as in the paper's table, the model in eval mode, its attack profile) of a restorer
    run folder, rebuilt from the saved model name and model_args."""
    path = checkpoint.find(run, "checkpoint", "train it with `driveguard train`")
    ckpt = checkpoint.load(path, device)
    if ckpt.get("model_name") not in MODELS:
        raise checkpoint.CheckpointError(
            f"{path} is not a restorer checkpoint (model {ckpt.get('model_name')!r})"
        )
    model = get_model(ckpt["model_name"], **model_args(ckpt)).to(device)
    model.load_state_dict(ckpt["model"])
    cfg = config_from_checkpoint(ckpt)
    loss = LOSS_NAMES.get(cfg.loss, cfg.loss)
    for field, _, label in TERMS:
        if getattr(cfg, field) > 0:
            loss += f" + {getattr(cfg, field):g} {label}"
    if cfg.clean_weight != 1.0:
        loss += f", clean x{cfg.clean_weight:g}"
    return f"{ckpt['model_name'].upper()}({loss})", model.eval(), cfg.attacks
