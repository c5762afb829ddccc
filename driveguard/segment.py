"""The segmentation model in the role of the paper's DeepLabv3, and its training on clean frames.

torchvision's DeepLabv3 does not import beside the CPU torch wheel this project pins, and
the evaluation must train from scratch on 2 CPU cores, so this is a small DeepLabv3 of our
own: a depthwise-separable backbone to 1/8 resolution with dilated convolutions (128
channels there, SegConfig.channels), an atrous spatial pyramid pooling head (rates 2, 4, 6
and image pooling), DeepLabv3+'s decoder that joins the 1/4-resolution features, and
bilinear upsampling. It is trained on clean train-town frames only, with no downloaded
weights: 16 epochs of crops under a warm-up + cosine schedule, then 4 epochs of whole frames
under a second, lower cosine (at test time the model sees whole frames: its image pooling
and its context are then those it trained on),
cross-entropy weighted by (class pixel share)^-0.5 so that rare classes count,
crops at a scale drawn from [1/2, 2] (DeepLab's own augmentation: a facade that fills half
the frame in a narrow street is then no new sight), and half the crops blurred and half given
another contrast (vary_quality), the ordinary augmentation a model trained on a large varied
dataset has had: without it, the model reads any softening of a frame (a restorer's, a
filter's) as a change of class; and half the crops given another saturation and a slightly
turned hue (vary_colour), so that how vivid a town is painted is no cue to a class. It reads
a frame as DeepLab is evaluated, averaging the log-probabilities of the frame and of its
mirror image at three scales, with the class weights' tilt toward rare classes half taken
back out (class_prior): weighted training over-predicts the rare classes.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.utils.data import Dataset as TorchDataset

from driveguard import checkpoint
from driveguard.checkpoint import LAST
from driveguard.config import SegConfig
from driveguard.data import FrameCache, check_crop, load_split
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
from driveguard.metrics import IGNORE, Confusion
from driveguard.models import SeparableConv
from simdata import classes


class ASPP(nn.Module):
    """Atrous spatial pyramid pooling: a 1x1 branch, dilated branches and image pooling."""

    def __init__(self, in_chs: int, out_chs: int, rates: tuple[int, ...] = (2, 4, 6)) -> None:
        super().__init__()
        self.branches = nn.ModuleList(
            [nn.Sequential(nn.Conv2d(in_chs, out_chs, 1, bias=False), nn.BatchNorm2d(out_chs), nn.ReLU(True))]
            + [SeparableConv(in_chs, out_chs, dilation=r) for r in rates]
        )
        self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(in_chs, out_chs, 1), nn.ReLU(True))
        self.project = nn.Sequential(
            nn.Conv2d(out_chs * (len(rates) + 2), out_chs, 1, bias=False),
            nn.BatchNorm2d(out_chs),
            nn.ReLU(True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = F.interpolate(self.pool(x), size=x.shape[-2:], mode="nearest")
        return self.project(torch.cat([b(x) for b in self.branches] + [pooled], dim=1))


# the scales classify reads a frame at: the best val mIoU of the sets tried (docs/results.md)
TEST_SCALES = (0.75, 1.0, 1.25)
# vary_colour's ranges
SATURATION_SCALE = (0.5, 1.5)
HUE_TURN_DEG = 10


class SegNet(nn.Module):
    """(B, 3, H, W) in [0, 1] -> (B, n_classes, H, W) logits.

    DeepLabv3+'s layout: the ASPP output at 1/8 is upsampled to 1/4 and joined with the
    backbone's 1/4 features, which keep the thin and small classes (poles, signs, people)."""

    arch = "deeplabv3plus-sep-1"

    def __init__(self, n_classes: int = classes.N_CLASSES, width: int = SegConfig.channels) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, 32, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(32),
            nn.ReLU(True),
            SeparableConv(32, 64, stride=2),
        )
        self.body = nn.Sequential(
            SeparableConv(64, width, stride=2),
            SeparableConv(width, width, dilation=2),
            SeparableConv(width, width, dilation=4),
        )
        self.head = ASPP(width, width)
        self.low = nn.Sequential(nn.Conv2d(64, 32, 1, bias=False), nn.BatchNorm2d(32), nn.ReLU(True))
        self.fuse = nn.Sequential(SeparableConv(width + 32, width), SeparableConv(width, width))
        self.classifier = nn.Conv2d(width, n_classes, 1)
        # added to the log-probabilities when classifying: -logit_adjust * log(class weight),
        # set by train_seg and load_segnet (not a weight: older checkpoints load as they are)
        self.register_buffer("prior", torch.zeros(n_classes), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low = self.stem(x)  # 1/4
        high = F.interpolate(
            self.head(self.body(low)), size=low.shape[-2:], mode="bilinear", align_corners=False
        )
        logits = self.classifier(self.fuse(torch.cat([high, self.low(low)], dim=1)))
        return F.interpolate(logits, size=x.shape[-2:], mode="bilinear", align_corners=False)

    def classify(self, x: torch.Tensor, scales: tuple[float, ...] = TEST_SCALES) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> (B, H, W) class ids: the mean log-probabilities of the
        frame and of its mirror image, each at every one of `scales` (DeepLab's evaluation),
        plus `prior`."""
        size = x.shape[-2:]
        scores = 0.0
        for scale in scales:
            scaled = x
            if scale != 1.0:
                shape = tuple(max(8, round(side * scale)) for side in size)
                scaled = F.interpolate(x, size=shape, mode="bilinear", align_corners=False)
            both = self(scaled).log_softmax(1) + self(scaled.flip(-1)).log_softmax(1).flip(-1)
            if scale != 1.0:
                both = F.interpolate(both, size=size, mode="bilinear", align_corners=False)
            scores = scores + both
        return (scores / (2 * len(scales)) + self.prior[:, None, None]).argmax(1)


def class_prior(weights: torch.Tensor, adjust: float) -> torch.Tensor:
    """What classify adds to the log-probabilities of a model trained with cross-entropy
    weighted by `weights`: -adjust * log(weight) for every class with a weight. That
    weighting tilts the model's probabilities by the weights, toward the rare classes, so
    it over-predicts them (on the default test town, 200k pixels called TrafficLight for
    60 true ones); adjust=1 takes the tilt back out, 0 keeps it (docs/results.md)."""
    prior = torch.zeros_like(weights, dtype=torch.float32)
    present = weights > 0
    prior[present] = -adjust * torch.log(weights[present].float())
    return prior


class SegFrames(TorchDataset):
    """Clean (rgb, labels) frames of one split; training crops with a seeded flip."""

    def __init__(
        self,
        root,
        split: str,
        *,
        crop: tuple[int, int] | None = None,
        augment: bool = False,
        seed: int = 0,
        limit: int | None = None,
        cache: bool = False,
        quality: float = 0.0,
        colour: float = 0.0,
        zoom: float = 1.0,
    ) -> None:
        self.dataset, self.items, size = load_split(root, split, limit=limit)
        self.cache = FrameCache(self.dataset, ("rgb", "labels"), enabled=cache)
        check_crop(crop, size)
        self.size, self.crop, self.augment, self.seed, self.epoch = size, crop, augment, seed, 0
        self.quality, self.colour, self.zoom = quality, colour, zoom

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        episode, i = self.items[index]
        frame = self.cache.load(episode, i)
        rgb, labels = frame["rgb"], frame["labels"]
        if self.crop is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            cw, ch = self.crop
            # the region the crop shows: the crop's size, or under `zoom` that size / a scale
            # drawn log-uniformly from [1/zoom, zoom], as far as the frame holds it
            scale = float(np.exp(rng.uniform(-1, 1) * np.log(self.zoom))) if self.augment else 1.0
            rw, rh = min(self.size[0], round(cw / scale)), min(self.size[1], round(ch / scale))
            x0 = int(rng.integers(self.size[0] - rw + 1)) if self.augment else (self.size[0] - rw) // 2
            y0 = int(rng.integers(self.size[1] - rh + 1)) if self.augment else (self.size[1] - rh) // 2
            rgb, labels = rgb[y0 : y0 + rh, x0 : x0 + rw], labels[y0 : y0 + rh, x0 : x0 + rw]
            if (rw, rh) != (cw, ch):
                rgb = cv2.resize(np.ascontiguousarray(rgb), (cw, ch), interpolation=cv2.INTER_LINEAR)
                labels = cv2.resize(
                    np.ascontiguousarray(labels), (cw, ch), interpolation=cv2.INTER_NEAREST_EXACT
                )
            if self.augment and rng.random() < 0.5:
                rgb, labels = rgb[:, ::-1], labels[:, ::-1]
            if self.augment and self.quality:
                rgb = vary_quality(rgb, rng, self.quality)
            if self.augment and self.colour:
                rgb = vary_colour(rgb, rng, self.colour)
        x = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float() / 255.0
        return {"rgb": x, "labels": torch.from_numpy(np.ascontiguousarray(labels)).long()}


def vary_quality(rgb: np.ndarray, rng: np.random.Generator, p: float) -> np.ndarray:
    """A camera's ordinary changes of image quality, each with probability p: a Gaussian
    blur (sigma 0.4-1.5 px, focus and motion) and a change of contrast and brightness
    (+-20%, +-8% of full scale, exposure). They are not the attacks (no noise, no lines,
    no blanks); they keep the model from relying on pixel-exact sharpness, as a model
    trained on a large varied dataset would not."""
    out = rgb
    if rng.random() < p:
        out = cv2.GaussianBlur(np.ascontiguousarray(out), (0, 0), float(rng.uniform(0.4, 1.5)))
    if rng.random() < p:
        contrast, shift = rng.uniform(0.8, 1.2), rng.uniform(-0.08, 0.08) * 255
        mean = out.reshape(-1, 3).mean(axis=0)
        out = np.clip((out - mean) * contrast + mean + shift, 0, 255).astype(np.uint8)
    return out


def vary_colour(rgb: np.ndarray, rng: np.random.Generator, p: float) -> np.ndarray:
    """With probability p, the crop's colours changed as a whole: its saturation scaled by
    SATURATION_SCALE and its hue turned by up to HUE_TURN_DEG, so that how vivid a town's
    palette is (the test town's is more so than the train towns') is less of a cue to a class.
    A hue turned by any angle (blue grass, red sky) cost val mIoU (docs/results.md)."""
    if rng.random() >= p:
        return rgb
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV).astype(np.int32)
    turn = int(rng.integers(-HUE_TURN_DEG // 2, HUE_TURN_DEG // 2 + 1))  # 8-bit hue: 2 degrees a step
    hsv[..., 0] = (hsv[..., 0] + turn) % 180
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(*SATURATION_SCALE), 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)


def class_weights(data: SegFrames, power: float) -> torch.Tensor:
    """Cross-entropy weights from the train frames' class shares: share^-power, mean 1 over
    the classes present (0 elsewhere), so thin and rare classes (signs, people, poles) count."""
    counts = np.zeros(classes.N_CLASSES, np.int64)
    for episode, i in data.items:
        counts += np.bincount(data.cache.load(episode, i)["labels"].ravel(), minlength=classes.N_CLASSES)
    counts[IGNORE] = 0
    present = counts > 0
    weights = np.zeros(classes.N_CLASSES)
    weights[present] = (counts[present] / counts.sum()) ** -power
    weights[present] /= weights[present].mean()
    return torch.tensor(weights, dtype=torch.float32)


@torch.no_grad()
def predict(model: SegNet, rgb: np.ndarray, device: torch.device) -> np.ndarray:
    """(H, W, 3) uint8 or float [0, 1] -> (H, W) uint8 class ids."""
    x = rgb.astype(np.float32) / (255.0 if rgb.dtype == np.uint8 else 1.0)
    ids = model.classify(torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None].to(device))
    return ids[0].cpu().numpy().astype(np.uint8)


def evaluate_seg(model: SegNet, root: str, split: str, frames: int, device: torch.device) -> dict[str, Any]:
    model.eval()
    data = SegFrames(root, split, limit=frames)
    confusion = Confusion()
    for index in range(min(frames, len(data))):
        episode, i = data.items[index]
        frame = data.dataset.load_frame(episode, i, ("rgb", "labels"))
        confusion.add(frame["labels"], predict(model, frame["rgb"], device))
    model.train()
    return {
        "pixel_accuracy": confusion.pixel_accuracy(),
        "miou": confusion.mean_iou(),
        "iou": {classes.CLASSES[c].name: v for c, v in confusion.iou().items()},
    }


class _Segmenter:
    """The segmentation model in the training loop (driveguard.loop)."""

    def __init__(
        self, cfg: SegConfig, model: SegNet, optimizer, weights: torch.Tensor, device, finish_from: int
    ) -> None:
        self.cfg, self.model, self.optimizer, self.weights, self.device = (
            cfg,
            model,
            optimizer,
            weights,
            device,
        )
        self.finish_from = finish_from

    def step(self, batch, step: int, lr: float) -> tuple[torch.Tensor, int]:
        x, y = (t.to(self.device) for t in batch)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        if self.cfg.finish_norms == "running":  # the finish normalises as inference does
            norms_from_batches(self.model, step < self.finish_from)
        loss = F.cross_entropy(self.model(x), y, weight=self.weights, ignore_index=IGNORE)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss, len(x)

    def evaluate(self, step: int, epoch: int) -> tuple[float, dict[str, Any], dict[str, Any]]:
        metrics = evaluate_seg(self.model, self.cfg.data, "val", self.cfg.val_frames, self.device)
        columns = {"val_miou": metrics["miou"], "val_pixel_accuracy": metrics["pixel_accuracy"]}
        return metrics["miou"], metrics, columns

    def state(self, step: int, epoch: int, best: float, metrics: dict[str, Any]) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "model_name": "segnet",
            "arch": SegNet.arch,
            "step": step,
            "epoch": epoch,
            "best_val": best,
            "config": asdict(self.cfg),
            "metrics": metrics,
            "class_weights": self.weights.tolist(),
        }


# what `driveguard train-seg --resume` takes from the command line: how long, where and the
# finish (how long and the finish only where it names them: loop.PLANNED); the rest is the
# run's own
RESUME_MAY_CHANGE = (
    "epochs",
    "max_steps",
    "data",
    "out",
    "device",
    "finish_epochs",
    "finish_batch_size",
    "finish_lr",
    "finish_norms",
)


def seg_config_from_checkpoint(ckpt: dict[str, Any]) -> SegConfig:
    """The SegConfig a checkpoint was trained with; its channels read from its weights (a
    checkpoint saved before SegConfig.channels has none in its config), a setting it does
    not name at today's default."""
    saved = {**ckpt["config"], "channels": checkpoint_channels(ckpt)}
    saved["crop"] = tuple(saved["crop"])
    return SegConfig(**{f.name: saved[f.name] for f in fields(SegConfig) if f.name in saved})


def train_seg(
    cfg: SegConfig, *, resume: bool = False, progress: bool = True, named: Collection[str] | None = None
) -> dict[str, Any]:
    """Train the segmentation model on clean train frames; returns the last val metrics.
    `named`: the flags the command line gave, for a resumed run (loop.resumed_config)."""
    out, device = Path(cfg.out), pick_device(cfg.device)
    ckpt = open_run(out, resume, device)
    if ckpt is not None:
        _check_segnet(ckpt, out / LAST, f"delete {out} to train a new one there, or choose another --out")
        cfg = resumed_config(seg_config_from_checkpoint(ckpt), cfg, RESUME_MAY_CHANGE, named)
    torch.manual_seed(cfg.seed)
    data = SegFrames(
        cfg.data,
        "train",
        crop=cfg.crop,
        augment=True,
        seed=cfg.seed,
        cache=True,
        quality=cfg.quality,
        colour=cfg.colour,
        zoom=cfg.zoom,
    )
    SegFrames(cfg.data, "val")  # fail now if there is no val split
    model = SegNet(width=cfg.channels).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
    steps_per_epoch = max(1, len(data) // cfg.batch_size)
    total = (cfg.epochs + cfg.finish_epochs) * steps_per_epoch
    total = min(cfg.max_steps, total) if cfg.max_steps else total
    crop_steps = min(cfg.epochs * steps_per_epoch, total)  # then the whole-frame finish
    start = ckpt["step"] if ckpt is not None else 0

    def batches():
        for step in range(start, total):
            finish = step >= crop_steps
            # the finish's crop is the frame's size: the whole frame, zoomed in or flipped
            data.crop = data.size if finish else cfg.crop
            data.set_epoch(step // steps_per_epoch)
            size = cfg.finish_batch_size if finish else cfg.batch_size
            indices = batch_indices(cfg.seed, step, steps_per_epoch, len(data), size)
            samples = [data[int(i)] for i in indices]
            yield torch.stack([s["rgb"] for s in samples]), torch.stack([s["labels"] for s in samples])

    def lr(step: int) -> float:
        if step < crop_steps:
            return cosine_lr(cfg.lr, cfg.warmup, step, crop_steps)
        return cosine_lr(cfg.finish_lr, 0.0, step - crop_steps, total - crop_steps)

    plan = Plan(
        out,
        total=total,
        steps_per_epoch=steps_per_epoch,
        lr=lr,
        desc="segnet",
        log_fields=["step", "epoch", "loss", "val_miou", "val_pixel_accuracy"],
        start=start,
        best=ckpt["best_val"] if ckpt is not None else None,
        higher_is_better=True,
        progress=progress,
        metrics=ckpt["metrics"] if ckpt is not None else {},
    )
    with checkpoint.run_folder(out):
        weights = class_weights(data, cfg.balance).to(device)
        model.prior = class_prior(weights, cfg.logit_adjust)  # for the val metrics
        model.train()
        return fit(_Segmenter(cfg, model, optimizer, weights, device, crop_steps), plan, batches())


def _check_segnet(ckpt: dict[str, Any], path: Path, fix: str) -> dict[str, Any]:
    """`ckpt` (read from `path`), refused when it is not of this SegNet (`fix` says what to do)."""
    if ckpt.get("model_name") != "segnet":
        raise ValueError(f"{path} is a {ckpt.get('model_name')} checkpoint, not a segmentation model")
    if ckpt.get("arch") != SegNet.arch:
        raise ValueError(
            f"{path} holds an older segmentation model ({ckpt.get('arch') or 'deeplabv3-sep'}, "
            f"before the 1/4-resolution decoder); {fix}"
        )
    return ckpt


def load_segnet(run: str | Path, device: torch.device) -> SegNet:
    path = checkpoint.find(run, "segmentation checkpoint", "train one with `driveguard train-seg`")
    ckpt = _check_segnet(
        checkpoint.load(path, device),
        path,
        f"train a new one with `driveguard train-seg --out {run}-new` (or delete {run})",
    )
    cfg = ckpt["config"]
    model = SegNet(width=checkpoint_channels(ckpt)).to(device)
    model.load_state_dict(ckpt["model"])
    weights = ckpt.get("class_weights")
    if weights is None:  # a checkpoint from before the class prior
        weights = _recount_weights(cfg, path)
    adjust = cfg.get("logit_adjust", SegConfig.logit_adjust)
    model.prior = class_prior(torch.tensor(weights), adjust).to(device)
    return model.eval()


def checkpoint_channels(ckpt: dict[str, Any]) -> int:
    """The channels of a checkpoint's model, read from its weights (a checkpoint saved before
    SegConfig.channels has none in its config)."""
    return int(ckpt["model"]["classifier.weight"].shape[1])


def _recount_weights(cfg: dict[str, Any], path: Path) -> list[float]:
    """The class weights of a checkpoint saved before checkpoints held them, counted again
    from its training data; none (a prior of 0) where that data is gone."""
    try:
        data = SegFrames(cfg["data"], "train")
    except (FileNotFoundError, ValueError) as err:
        warnings.warn(
            f"{path} holds no class weights and its data is gone ({err}): no class prior", stacklevel=2
        )
        return [0.0] * classes.N_CLASSES
    return class_weights(data, cfg["balance"]).tolist()
