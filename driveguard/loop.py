"""The one training loop of driveguard: the restorers, the segmentation model and the attack
detector all train through `fit`.

A trainer says what one step does (`Trainer.step`: forward, loss, backward, update) and how
a checkpoint scores (`Trainer.evaluate`); the loop does the rest the same way for all three:
the learning rate of each step, the divergence check, the progress bar with images/s, the
CSV log (and TensorBoard where it is installed), validation at the set steps, and the last
and best checkpoints, each written whole (see driveguard.checkpoint). A resumed run passes
the step and best score of its last checkpoint and goes on as if it had never stopped.

    loop.fit(trainer, Plan(out, total=1000, validate_every=100, ...), batches)
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm import tqdm

from driveguard import checkpoint

LAST, BEST, LOG = checkpoint.LAST, checkpoint.BEST, "log.csv"


class Diverged(ValueError):
    """Training met a NaN or infinite loss; the checkpoints on disk are the last good ones."""


def stop_if_diverged(loss: float, step: int, out: Path) -> None:
    """Raise Diverged, naming the step and what is saved, if `loss` is not a finite number."""
    if math.isfinite(loss):
        return
    saved = (
        f"{out / LAST} keeps the last good state (step {checkpoint.load(out / LAST)['step']})"
        if (out / LAST).is_file()
        else "nothing was saved yet"
    )
    raise Diverged(
        f"the loss became {loss} at step {step}; training stopped and {saved}. Try a lower --lr "
        "in a new --out"
    )


def cosine_lr(peak: float, warmup: float, step: int, total: int) -> float:
    """Linear warm-up over `warmup` of the `total` steps, then a cosine from `peak` to 1% of it."""
    warm = max(1, round(warmup * total))
    if step < warm:
        return peak * (step + 1) / warm
    t = (step - warm) / max(1, total - warm)
    floor = 0.01 * peak
    return floor + (peak - floor) * 0.5 * (1.0 + math.cos(math.pi * min(t, 1.0)))


def batch_indices(seed: int, step: int, steps_per_epoch: int, n: int, batch_size: int) -> np.ndarray:
    """The sample indices of `step`: a slice of its epoch's permutation, seeded by (seed, epoch)."""
    epoch, k = divmod(step, steps_per_epoch)
    order = np.random.default_rng([seed, epoch]).permutation(n)
    return order[k * batch_size : (k + 1) * batch_size]


def norms_from_batches(model: torch.nn.Module, on: bool) -> None:
    """Whether `model`'s BatchNorm layers normalise a training batch by its own statistics
    (and update their running ones), or by their running statistics as at inference.

    Called at every step: validation puts the model back into train mode."""
    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.train(on)


def pick_device(name: str) -> torch.device:
    """auto (CUDA when present), cpu or cuda."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def open_run(out: Path, resume: bool, device: torch.device | str, what: str = "run") -> dict[str, Any] | None:
    """The last checkpoint of the run in `out` when resuming, None for a new run; refuses to
    resume a run that is not there, and to start one over another."""
    path = out / LAST
    if resume:
        if not path.is_file():
            raise FileNotFoundError(f"nothing to resume: {path} does not exist")
        return checkpoint.load(path, device)
    if path.exists():
        hint = (
            "pass --resume to continue it, or choose another --out"
            if what == "run"
            else "choose another --out"
        )
        raise FileExistsError(f"{out} already holds a {what}; {hint}")
    return None


# how long a run trains and how its finish runs: kept from the run on a command-line resume
# that does not name them (`--resume` alone ends a run as it was planned)
PLANNED = ("epochs", "max_steps", "finish_epochs", "finish_batch_size", "finish_lr", "finish_norms")


def resumed_config(saved, given, may_change: tuple[str, ...], named: Collection[str] | None = None):
    """The config a resumed run goes on with: `saved`, the run's own (from its checkpoint),
    but for the fields named in `may_change` (how long, where, its finish), taken from
    `given`, the command line's. With `named`, the flags the command line gave, a PLANNED
    field it did not give stays the run's own, so that `--resume --epochs 16` lengthens a run
    and `--resume` alone does not shorten or lengthen it to the default."""
    take = [n for n in may_change if named is None or n not in PLANNED or n in named]
    return replace(saved, **{name: getattr(given, name) for name in take})


class Trainer(Protocol):
    """What one kind of model brings to the loop."""

    def step(self, batch: Any, step: int, lr: float) -> tuple[torch.Tensor, int]:
        """One optimisation step on `batch` at learning rate `lr`: (the loss, images in the batch)."""
        ...

    def evaluate(self, step: int, epoch: int) -> tuple[float, dict[str, Any], dict[str, Any]]:
        """Validation after `step`: (score, metrics kept in the checkpoint, columns for the log)."""
        ...

    def state(self, step: int, epoch: int, best: float, metrics: dict[str, Any]) -> dict[str, Any]:
        """The checkpoint after `step` (model, optimizer and whatever resuming needs)."""
        ...


@dataclass
class Plan:
    """How long a run trains, from where, and when it validates."""

    out: Path
    total: int  # steps in all
    steps_per_epoch: int
    lr: Callable[[int], float]  # the learning rate of step i (0-based)
    desc: str  # the progress bar's label
    log_fields: list[str]
    validate_every: int = 0  # 0: at the end of every epoch (and at the last step)
    start: int = 0  # the step a resumed run goes on from
    best: float | None = None  # the best score so far
    higher_is_better: bool = False
    rank: int = 0  # under torchrun, only rank 0 validates, logs and saves
    world: int = 1
    tensorboard: bool = False
    progress: bool = True
    metrics: dict[str, Any] = field(default_factory=dict)  # what a resumed run's checkpoint held


def _validates(plan: Plan, step: int) -> bool:
    every = plan.validate_every or plan.steps_per_epoch
    return step % every == 0 or step == plan.total


def fit(trainer: Trainer, plan: Plan, batches: Iterable[Any]) -> dict[str, Any]:
    """Train over `batches` (one per step, from plan.start on) and return the last validation
    metrics, with `images_per_s` (validation left out)."""
    out, step, metrics = Path(plan.out), plan.start, dict(plan.metrics)
    best = plan.best if plan.best is not None else (-math.inf if plan.higher_is_better else math.inf)
    lead = plan.rank == 0
    writer = _tensorboard(out) if plan.tensorboard and lead else None
    bar = tqdm(
        total=plan.total,
        initial=step,
        desc=plan.desc,
        unit="step",
        disable=None if plan.progress and lead else True,
    )
    started, images, validating = time.perf_counter(), 0, 0.0
    for batch in batches:
        if step >= plan.total:
            break
        epoch, lr = step // plan.steps_per_epoch, plan.lr(step)
        loss_tensor, n = trainer.step(batch, step, lr)
        loss = loss_tensor.item()
        step += 1
        stop_if_diverged(loss, step, out)
        images += n * plan.world
        bar.update(1)
        seconds = time.perf_counter() - started - validating
        bar.set_postfix(loss=f"{loss:.4f}", img_s=f"{images / max(seconds, 1e-9):.1f}")
        row: dict[str, Any] = {"step": step, "epoch": epoch, "loss": loss, "lr": lr}
        if lead and _validates(plan, step):
            t0 = time.perf_counter()
            score, metrics, columns = trainer.evaluate(step, epoch)
            validating += time.perf_counter() - t0
            row.update(columns)
            improved = score > best if plan.higher_is_better else score < best
            state = trainer.state(step, epoch, score if improved else best, metrics)
            checkpoint.save(state, out / LAST)
            if improved:
                best = score
                checkpoint.save(state, out / BEST)
        if lead:
            log_row(out / LOG, row, plan.log_fields)
            if writer is not None:
                for key, value in row.items():
                    if key not in ("step", "epoch"):
                        writer.add_scalar(key, value, step)
    bar.close()
    if writer is not None:
        writer.close()
    metrics["images_per_s"] = images / max(time.perf_counter() - started - validating, 1e-9)
    return metrics


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: PLC0415 - an optional extra
    except ImportError:
        return None
    return SummaryWriter(str(out / "tb"))


def log_row(path: Path, row: dict[str, Any], fields: list[str]) -> None:
    """Append one row to a CSV log (header first when the file is new)."""
    new = not path.exists()
    if not new:  # a log begun by an older version keeps its own columns
        with path.open(newline="", encoding="utf-8") as f:
            fields = next(csv.reader(f), None) or fields
    with path.open("a", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow(row)
