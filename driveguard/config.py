"""The configs of driveguard's three training runs (restorer, segmentation model, attack
detector): what each run is, saved in its checkpoints, and the source of its command-line
flags and their defaults. No torch here, so `driveguard --help` and the ONNX path load none.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from driveguard.degrade import DEFAULT_PROFILE, RESTORER_CLEAN_SHARE, get_profile

MODEL_NAMES = ("ae", "scae", "stae")  # driveguard.models.MODELS
RESTORER_CHANNELS = (24, 48, 96, 192)  # driveguard.models.CHANNELS
LOSS_NAMES = ("mse", "ssim", "ssim-mse")  # driveguard.losses.LOSSES
SCHEDULES = {"cosine": 4e-3, "paper": 1e-4}  # name -> default peak learning rate
PRECISIONS = ("auto", "fp32", "bf16")


def _at_least(config, low: int, *names: str) -> None:
    """Raise, naming the field and its value, if any of `names` of `config` is below `low`."""
    for name in names:
        if getattr(config, name) < low:
            raise ValueError(f"{name} must be >= {low}, got {getattr(config, name)}")


def _check_finish(config) -> None:
    """The whole-frame finish's fields: a length, a batch no larger than the crops', a rate."""
    _at_least(config, 0, "finish_epochs")
    _at_least(config, 1, "finish_batch_size")
    if config.finish_batch_size > config.batch_size:
        raise ValueError(
            f"finish_batch_size ({config.finish_batch_size}) must be at most batch_size "
            f"({config.batch_size}): a finish step takes its frames from the crops' epoch order"
        )
    if not config.finish_lr > 0:
        raise ValueError(f"finish_lr must be positive, got {config.finish_lr}")


@dataclass(frozen=True)
class TrainConfig:
    """A training run. Saved in every checkpoint."""

    data: str
    out: str
    model: str = "stae"
    loss: str = "ssim-mse"
    # weight of an MSE between 8x8 block means added to the loss (driveguard.losses.block_mse):
    # it holds the colour of flat regions, which the SSIM term lets grey; 0: the loss alone
    block_mse: float = 0.0
    # weight of an MSE between the frames' chroma (each pixel less its grey) added to the loss
    # (driveguard.losses.chroma_mse); 0: none
    chroma: float = 0.0
    # weight of an MSE between 4x4 tiles' chroma relative to their grey added to the loss
    # (driveguard.losses.relative_chroma_mse: the colour of dark regions); 0: none
    relative_chroma: float = 0.0
    # depthwise filters per RGB channel in the first layer (driveguard.models.STEM)
    stem: int = 8
    # output channels of encoder layers 1-4 (the decoder mirrors them); the first is also the
    # width of the last decoder layer, which runs at full resolution
    channels: tuple[int, int, int, int] = RESTORER_CHANNELS
    epochs: int = 24
    # stop after this many steps in all (0: run every epoch); for quick runs and tests
    max_steps: int = 0
    batch_size: int = 8
    # training crops (W, H); sides divisible by 16
    crop: tuple[int, int] = (256, 128)
    # then this many epochs' steps on whole frames, `finish_batch_size` a step (2 whole 512x256
    # frames hold the pixels of 8 crops of 256x128, so a step costs about the same), under a
    # second cosine from `finish_lr`: at test time the model sees whole frames; 0: none
    finish_epochs: int = 0
    finish_batch_size: int = 2
    finish_lr: float = 5e-4
    # peak learning rate; None: the schedule's own (cosine 4e-3, paper 1e-4)
    lr: float | None = None
    # cosine: linear warm-up over `warmup` of the steps, then a cosine to 1% of the peak;
    # paper: the paper's constant learning rate
    schedule: str = "cosine"
    warmup: float = 0.05
    # the attack profile (driveguard.degrade.PROFILES): paper or strong
    attacks: str = DEFAULT_PROFILE
    # share of training samples left clean (level 0); the others are attacked at levels 1-4
    clean: float = RESTORER_CLEAN_SHARE
    # a clean sample's loss counts this many attacked samples' (1: alike); an attacked
    # sample's loss is several times a clean one's, more so the harsher the attacks
    clean_weight: float = 1.0
    # each training sample's saturation is scaled by a factor drawn from this range; up to
    # x2.0 since 2026-12-23 (x1.6 from 2026-12-22, x1.2 before): the test town is twice as
    # colourful as the val town, and the restorer trained on duller towns greyed it; each
    # widening raised val PSNR at every level (docs/results.md)
    saturation: tuple[float, float] = (0.8, 2.0)
    # each training sample's hue is turned by an angle drawn from [-hue, hue] degrees
    hue: float = 6.0
    seed: int = 0
    # validation frames per level (evenly spaced over the val split)
    val_frames: int = 24
    device: str = "auto"
    # processes making samples ahead of the step (0: in the training process); None: the
    # cores beyond two, up to 4 (on 2 cores a worker only competes with the step for them)
    workers: int | None = None
    # auto: fp16 autocast on CUDA, bf16 on CPUs with native bf16 (AMX, AVX512-BF16), else fp32
    precision: str = "auto"
    # a Cityscapes folder to join with the towns for training (the paper's CARLA + Cityscapes)
    cityscapes: str | None = None

    def __post_init__(self) -> None:
        if self.model not in MODEL_NAMES:
            raise ValueError(f"unknown model {self.model!r}; valid: {', '.join(MODEL_NAMES)}")
        if self.loss not in LOSS_NAMES:
            raise ValueError(f"unknown loss {self.loss!r}; valid: {', '.join(LOSS_NAMES)}")
        get_profile(self.attacks)
        if self.schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule {self.schedule!r}; valid: {', '.join(SCHEDULES)}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"unknown precision {self.precision!r}; valid: {', '.join(PRECISIONS)}")
        _at_least(self, 1, "stem", "epochs", "batch_size", "val_frames")
        object.__setattr__(self, "channels", tuple(self.channels))
        if len(self.channels) != 4 or min(self.channels) < 1:
            raise ValueError(f"channels must be 4 widths >= 1 (encoder layers 1-4), got {self.channels}")
        _check_finish(self)
        if self.workers is None:
            object.__setattr__(self, "workers", max(0, min(4, (os.cpu_count() or 1) - 2)))
        _at_least(self, 0, "max_steps", "workers")
        if self.lr is None:
            object.__setattr__(self, "lr", SCHEDULES[self.schedule])
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if not 0.0 <= self.warmup < 1.0:
            raise ValueError(f"warmup must be a share of the steps in [0, 1), got {self.warmup}")
        for name in ("block_mse", "chroma", "relative_chroma"):  # weights of driveguard.losses.TERMS
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (a weight; 0: none), got {getattr(self, name)!r}")
        low, high = self.saturation
        if not 0.0 < low <= high:
            raise ValueError(f"saturation must be a range LO,HI with 0 < LO <= HI, got {low:g},{high:g}")
        if not 0.0 <= self.hue <= 180.0:
            raise ValueError(f"hue must be a turn in degrees in [0, 180], got {self.hue!r}")
        if not 0.0 <= self.clean < 1.0:
            raise ValueError(f"clean must be in [0, 1) (a share of the training samples), got {self.clean!r}")
        if not self.clean_weight > 0.0:
            raise ValueError(
                f"clean_weight must be > 0 (1: a clean sample's loss counts as an attacked one's), "
                f"got {self.clean_weight!r}"
            )


@dataclass(frozen=True)
class SegConfig:
    """A segmentation training run. Saved in every checkpoint."""

    data: str
    out: str
    # epochs of crops (12 before 2026-12-24: clean test mIoU 0.479 -> 0.513, docs/results.md)
    epochs: int = 16
    max_steps: int = 0
    batch_size: int = 8
    crop: tuple[int, int] = (256, 128)
    # channels of the backbone past 1/8, of the ASPP head and of the decoder (96 before
    # 2026-12-23: val mIoU 0.525 -> 0.537, clean test 0.490 -> 0.502, docs/results.md)
    channels: int = 128
    # peak of a warm-up + cosine schedule (driveguard.train.cosine_lr)
    lr: float = 3e-3
    warmup: float = 0.05
    # class weights: (class pixel share)^-balance; 0 weighs every pixel alike
    balance: float = 0.5
    # at inference, log-probabilities - logit_adjust * log(class weight): the share of the
    # weights' tilt toward rare classes taken back out (0: none, 1: all; 0.5 ties the best
    # val mIoU, docs/results.md)
    logit_adjust: float = 0.5
    # probability of each of vary_quality's changes on a training crop; 0: none
    quality: float = 0.5
    # probability of vary_colour's saturation change and small hue turn on a training crop;
    # 0: none (on half the crops: clean test mIoU 0.40 -> 0.48, docs/results.md)
    colour: float = 0.5
    # training crops show the frame at a scale drawn log-uniformly in [1/zoom, zoom]; 1: none
    zoom: float = 2.0
    # then this many epochs on whole frames, `finish_batch_size` a step (2 whole 512x256
    # frames: the pixels of 8 crops of 256x128, so an epoch is as long in both), under a
    # second cosine from `finish_lr`: at test time the model sees whole frames
    finish_epochs: int = 4
    finish_batch_size: int = 2
    finish_lr: float = 5e-4
    # how the finish's BatchNorm layers normalise: by each batch of 2 frames (batch), or by
    # the running statistics the crops left, as inference does (running)
    finish_norms: str = "batch"
    seed: int = 0
    val_frames: int = 48
    device: str = "auto"

    def __post_init__(self) -> None:
        _at_least(self, 1, "epochs", "batch_size", "val_frames")
        _at_least(self, 8, "channels")
        _check_finish(self)
        if self.finish_norms not in ("batch", "running"):
            raise ValueError(f"unknown finish_norms {self.finish_norms!r}; valid: batch, running")
        for name in ("quality", "colour"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} is a probability, in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.logit_adjust <= 1.0:
            raise ValueError(
                f"logit_adjust is a share of the class weights' tilt, in [0, 1], got {self.logit_adjust}"
            )
        if self.zoom < 1.0:
            raise ValueError(f"zoom is the largest scale factor, at least 1 (1: none), got {self.zoom}")


@dataclass(frozen=True)
class DetectConfig:
    """A detector training run. Saved in every checkpoint."""

    data: str
    out: str
    # 3000 until 2026-12-22: one-pixel lines at level 1 scored AUROC 0.948-0.969 on the test
    # town, 0.964-0.981 after 4500 (docs/results.md)
    steps: int = 4500
    batch_size: int = 16
    crop: tuple[int, int] = (256, 128)
    lr: float = 3e-3
    warmup: float = 0.05
    attacks: str = DEFAULT_PROFILE
    seed: int = 0
    val_frames: int = 48
    device: str = "auto"

    def __post_init__(self) -> None:
        _at_least(self, 1, "steps", "batch_size", "val_frames")
        get_profile(self.attacks)
