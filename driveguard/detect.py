"""Attack detection: a small model that tells an attacked frame from a clean one.

The paper leaves detection to future work. This detector gives each frame P(attacked) and
an estimated level (0-4). It reads the frame and a map of the pixels that are exactly
black or exactly white in every channel: a dead region or a stuck line shows such values,
and no clean frame this project renders holds one (sampled over every split), while the
dark windows of a town at night, which a black blank region resembles, are above black. It
is fully convolutional: a 4x4 convolution at stride 4 reads every pixel once (16 learned
filters over each 4x4 patch, so single noisy pixels and one-pixel lines reach it), two
stride-2 3x3 convolutions (32 channels) and one 3x3 convolution at stride 1 follow, and
global average, max and min pooling (lines are local peaks, a blank region a flat patch)
feed two linear heads. About 27 M multiply-adds at 512x256.

On footage whose clean frames do saturate (a real camera's highlights, crushed blacks at
night), the map is no longer a sure sign: a detector for such a camera should be trained on
its frames, to learn how much saturation is ordinary.

`driveguard train-detect` trains it on the train towns with the restorers' own sampling
(one clean frame in four, else levels 1-4 under the attack profile, or one kind of attack
alone for half of the attacked frames); `driveguard eval --detector RUN` reports its AUROC
clean-vs-level for every level and kind of attack, and a gated row: a restorer applied
only to the frames the detector flags.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from driveguard import checkpoint, seeds
from driveguard.config import DetectConfig
from driveguard.data import RestorationFrames, evaluation_frames
from driveguard.degrade import (
    ARTIFACTS,
    CLEAN_SHARE,
    DEFAULT_PROFILE,
    LEVELS,
    NOISES,
    Attack,
    get_profile,
    sample_attack,
)
from driveguard.loop import Plan, batch_indices, cosine_lr, fit, open_run, pick_device

THRESHOLD = 0.5  # P(attacked) above which a frame counts as attacked


class Detector(nn.Module):
    """(B, 3, H, W) in [0, 1] -> (B,) logit of "attacked" and (B, 5) level logits."""

    arch = "detector-v2"
    threshold = THRESHOLD  # the flagging threshold; a trained one comes from its checkpoint
    attacks = DEFAULT_PROFILE  # the attack profile it was trained on; from its checkpoint too

    def __init__(self, width: int = 32) -> None:
        super().__init__()

        def block(cin: int, cout: int, kernel: int, stride: int) -> list[nn.Module]:
            pad = (kernel - 1) // 2 if stride < kernel else 0
            return [nn.Conv2d(cin, cout, kernel, stride, pad, bias=False), nn.BatchNorm2d(cout), nn.ReLU()]

        # the frame and a map of its pixels at the range's ends, exactly black or white in
        # every channel (a dead region, a stuck line: never in a rendered clean frame);
        # 4x4 patches at stride 4 (each pixel read once), two stride-2 3x3 convolutions,
        # and a 3x3 one that joins neighbouring cells (a line or an edge 50 px long)
        self.features = nn.Sequential(
            *block(4, 16, 4, 4),
            *block(16, width, 3, 2),
            *block(width, width, 3, 2),
            *block(width, width, 3, 1),
        )
        self.attacked = nn.Linear(3 * width, 1)
        self.level = nn.Linear(3 * width, len(LEVELS))

    @staticmethod
    def ends(x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 1, H, W): 1 where a pixel is exactly black or exactly white in
        all three channels, else 0."""
        # on [0, 1] the channels sum to 0 only where all are 0, and to 3 only where all are 1.
        # The sum is a product with ones: faster than a reduction over the channel axis in
        # torch, and on ONNX Runtime 160 us against 700-800 us at 512x256 (its profiler, 2
        # threads). No `out=` either, so that an ONNX export traces the whole function.
        b, c, h, w = x.shape
        total = torch.matmul(x.new_ones(1, c), x.reshape(b, c, h * w)).reshape(b, 1, h, w)
        return torch.logical_or(total <= 0, total >= 3).to(x.dtype)

    @classmethod
    def inputs(cls, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 4, H, W): the frame centred on 0, and its map of `ends`."""
        return torch.cat([x - 0.5, cls.ends(x)], dim=1)

    def heads(self, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, C, h, w) -> the attacked logit (B,) and the level logits (B, 5)."""
        pooled = torch.cat([f.mean(dim=(2, 3)), f.amax(dim=(2, 3)), f.amin(dim=(2, 3))], dim=1)
        return self.attacked(pooled)[:, 0], self.level(pooled)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.heads(self.features(self.inputs(x)))


class DetectorGraph(nn.Module):
    """An eval-mode detector rewritten for inference, with the same outputs (to float
    rounding): what `load_detector` gives and `driveguard export` writes.

    The first convolution has no padding (4x4 at stride 4), so centring its input on 0 only
    shifts each output channel by a constant: that shift and its BatchNorm fold into one bias,
    and the convolution runs as one over the frame plus one over the map of `ends`, added. No
    subtraction and no concatenation over the whole frame are left: at 512x256, batch 1, 1.15x
    the frames/s on ONNX Runtime; on torch 1.9x in a process that runs only the detector, and
    no gain in `driveguard bench` (after the restorers have run, the unfolded model is as fast)."""

    def __init__(self, model: Detector) -> None:
        super().__init__()
        self.model = model.eval()
        self.threshold, self.attacks = model.threshold, model.attacks
        conv, norm = model.features[0], model.features[1]
        assert conv.padding == (0, 0) and conv.stride == conv.kernel_size, "the fold needs no padding"
        scale = (norm.weight / torch.sqrt(norm.running_var + norm.eps)).detach()
        weight = conv.weight.detach() * scale[:, None, None, None]
        bias = (norm.bias - norm.running_mean * scale).detach() - 0.5 * weight[:, :3].sum(dim=(1, 2, 3))
        self.frame = nn.Conv2d(3, conv.out_channels, conv.kernel_size, conv.stride)
        self.map = nn.Conv2d(1, conv.out_channels, conv.kernel_size, conv.stride, bias=False)
        self.frame.weight.data, self.frame.bias.data = weight[:, :3].clone(), bias
        self.map.weight.data = weight[:, 3:].clone()
        self.rest = model.features[3:]  # after the first convolution, BatchNorm and ReLU

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        first = F.relu(self.frame(x) + self.map(Detector.ends(x)))
        return self.model.heads(self.rest(first))


class Probabilities(nn.Module):
    """A detector whose first output is P(attacked) instead of its logit (the exported graph)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logit, levels = self.model(x)
        return torch.sigmoid(logit), levels


@torch.no_grad()
def predict(model: Detector | DetectorGraph, frames: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """P(attacked) (B,) and the estimated level (B,) of a batch of frames (B, 3, H, W)."""
    logit, levels = model(frames)
    return torch.sigmoid(logit).cpu().numpy(), levels.argmax(dim=1).cpu().numpy()


def auroc(clean: np.ndarray, attacked: np.ndarray) -> float:
    """Area under the ROC curve of scores that should be higher for attacked frames: the
    probability that an attacked frame outscores a clean one (ties count half), from ranks."""
    scores = np.concatenate([clean, attacked])
    order = scores.argsort(kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    # average ranks over ties
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    for start, n in zip(first, counts):
        ranks[order[start : start + n]] = start + (n + 1) / 2.0
    n_clean, n_attacked = len(clean), len(attacked)
    u = ranks[n_clean:].sum() - n_attacked * (n_attacked + 1) / 2.0
    return float(u / (n_clean * n_attacked))


def _validate(model: Detector, cfg: DetectConfig, device: torch.device) -> dict[str, float]:
    """Val-town AUROC clean-vs-attacked (levels 1-4 pooled) and level accuracy, whole frames."""
    model.eval()
    scores: dict[int, list[float]] = {level: [] for level in LEVELS}
    hits = total = 0
    for level in LEVELS:
        seed = seeds.offset(cfg.seed, seeds.VAL_ATTACKS)
        val = RestorationFrames(
            cfg.data, "val", level=level, seed=seed, limit=cfg.val_frames, attacks=cfg.attacks
        )
        for index in range(min(cfg.val_frames, len(val))):
            p, est = predict(model, val[index]["degraded"][None].to(device))
            scores[level].append(float(p[0]))
            hits += int(est[0] == level)
            total += 1
    model.train()
    attacked = np.concatenate([scores[level] for level in LEVELS[1:]])
    return {"val_auroc": auroc(np.array(scores[0]), attacked), "val_level_accuracy": hits / max(total, 1)}


SINGLE_KIND_SHARE = 0.5  # of attacked training frames: one kind of attack alone (see attack_kinds)


def _batch(cleans: list[torch.Tensor], cfg: DetectConfig, step: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Attack a batch of clean crops: one in four stays clean, the rest get a level 1-4 and
    the profile's own attack or, for SINGLE_KIND_SHARE of them, one kind alone, so that an
    artifact without noise is seen too. Seeded by (seed, step)."""
    rng = seeds.detect_batch(cfg.seed, step)
    frames, levels = [], []
    for clean in cleans:
        image = clean.numpy().transpose(1, 2, 0)
        level = 0 if rng.random() < CLEAN_SHARE else int(rng.integers(1, 5))
        if level and rng.random() < SINGLE_KIND_SHARE:
            kinds = attack_kinds(level, cfg.attacks)
            attack = kinds[str(rng.choice(list(kinds)))]
        else:
            attack = sample_attack(level, rng, cfg.attacks)
        frames.append(torch.from_numpy(attack.apply(image, rng).transpose(2, 0, 1).copy()))
        levels.append(level)
    return torch.stack(frames), torch.tensor(levels)


def _threshold(model: Detector, cfg: DetectConfig, device: torch.device) -> float:
    """The P(attacked) above which a frame is flagged: 0.5, or more if needed so that at most
    1% of the val town's clean frames (whole frames, as evaluated) are flagged."""
    val = RestorationFrames(
        cfg.data,
        "val",
        level=0,
        seed=seeds.offset(cfg.seed, seeds.VAL_ATTACKS),
        limit=4 * cfg.val_frames,
        attacks=cfg.attacks,
    )
    scores = np.array([predict(model, val[i]["clean"][None].to(device))[0][0] for i in range(len(val))])
    return float(max(THRESHOLD, np.quantile(scores, 0.99))) if len(scores) else THRESHOLD


class _Detecting:
    """The detector in the training loop (driveguard.loop)."""

    def __init__(self, cfg: DetectConfig, model: Detector, optimizer, device) -> None:
        self.cfg, self.model, self.optimizer, self.device = cfg, model, optimizer, device

    def step(self, batch, step: int, lr: float) -> tuple[torch.Tensor, int]:
        x, level = batch
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        logit, level_logits = self.model(x)
        loss = F.binary_cross_entropy_with_logits(logit, (level > 0).float()) + 0.5 * F.cross_entropy(
            level_logits, level
        )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss, len(x)

    def evaluate(self, step: int, epoch: int) -> tuple[float, dict[str, Any], dict[str, Any]]:
        metrics = _validate(self.model, self.cfg, self.device)
        columns = dict(metrics)
        self.model.eval()
        metrics["threshold"] = _threshold(self.model, self.cfg, self.device)
        self.model.train()
        return metrics["val_auroc"], metrics, columns

    def state(self, step: int, epoch: int, best: float, metrics: dict[str, Any]) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "model_name": "detector",
            "threshold": metrics["threshold"],
            "arch": Detector.arch,
            "step": step,
            "config": asdict(self.cfg),
            "attacks": self.cfg.attacks,
            "metrics": metrics,
        }


VALIDATE_EVERY = 250  # steps


def train_detector(cfg: DetectConfig, *, progress: bool = True) -> dict[str, Any]:
    """Train the detector; returns the last validation metrics and images/s."""
    out, device = Path(cfg.out), pick_device(cfg.device)
    open_run(out, False, device, what="detector run")
    torch.manual_seed(cfg.seed)
    data = RestorationFrames(
        cfg.data, "train", crop=cfg.crop, augment=True, level=0, seed=cfg.seed, attacks=cfg.attacks
    )
    RestorationFrames(cfg.data, "val", limit=1)  # fail now if there is no val split
    model = Detector().to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    steps_per_epoch = max(1, len(data) // cfg.batch_size)

    def batches():
        for step in range(cfg.steps):
            data.set_epoch(step // steps_per_epoch)
            indices = batch_indices(cfg.seed, step, steps_per_epoch, len(data), cfg.batch_size)
            x, level = _batch([data[int(i)]["clean"] for i in indices], cfg, step)
            yield x.to(device), level.to(device)

    plan = Plan(
        out,
        total=cfg.steps,
        steps_per_epoch=steps_per_epoch,
        lr=lambda i: cosine_lr(cfg.lr, cfg.warmup, i, cfg.steps),
        desc="detector",
        log_fields=["step", "loss", "val_auroc", "val_level_accuracy"],
        validate_every=VALIDATE_EVERY,
        higher_is_better=True,
        progress=progress,
    )
    with checkpoint.run_folder(out):
        return fit(_Detecting(cfg, model, optimizer, device), plan, batches())


def load_detector(run: str | Path, device: torch.device | str = "cpu") -> DetectorGraph:
    """The run's detector (best.pt, else last.pt) in eval mode, as a DetectorGraph, with the
    threshold and attack profile of its checkpoint."""
    path = checkpoint.find(Path(run), "detector checkpoint", "train one with `driveguard train-detect`")
    ckpt = checkpoint.load(path, device)
    if ckpt.get("model_name") != "detector":
        raise checkpoint.CheckpointError(
            f"{path} is not a detector checkpoint (model {ckpt.get('model_name')!r}); "
            "train one with `driveguard train-detect`"
        )
    if ckpt.get("arch") != Detector.arch:
        raise checkpoint.CheckpointError(
            f"{path} holds an older detector ({ckpt.get('arch')}, before {Detector.arch}); delete "
            f"{Path(run)} and train a new one with `driveguard train-detect` (make eval does)"
        )
    model = Detector().to(device)
    model.load_state_dict(ckpt["model"])
    model.threshold = float(ckpt.get("threshold", THRESHOLD))
    model.attacks = str(ckpt.get("attacks", DEFAULT_PROFILE))
    return DetectorGraph(model.eval())


def attack_kinds(level: int, profile: str) -> dict[str, Attack]:
    """One attack per kind at `level`: each noise alone, and each artifact alone (its noise at
    strength 0), under `profile`'s reading of the level."""
    prof = get_profile(profile)
    kinds = {noise: Attack(level=level, noises=(noise,), artifact=None, profile=prof) for noise in NOISES}
    for artifact in ARTIFACTS:
        kinds[artifact] = Attack(
            level=level, noises=("gaussian",), artifact=artifact, profile=prof, strength=(0.0,)
        )
    return kinds


@torch.no_grad()
def detection_report(
    model: Detector | DetectorGraph,
    data: str,
    profile: str,
    *,
    frames: int = 40,
    seed: int = 0,
    device: str = "cpu",
) -> dict[str, Any]:
    """AUROC clean-vs-level on the test town: per level for the profile's own attacks, and
    per level and kind of attack; level accuracy and the clean frames flagged, on
    `driveguard eval`'s own frames (driveguard.data.evaluation_frames)."""
    clean_set = evaluation_frames(data, 0, seed=seed, frames=frames, attacks=profile)
    n = min(frames, len(clean_set))
    cleans = [clean_set[i]["clean"].numpy().transpose(1, 2, 0) for i in range(n)]

    def scores(images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        x = torch.from_numpy(np.stack([im.transpose(2, 0, 1) for im in images])).to(device)
        return predict(model, x)

    clean_p, clean_level = scores(cleans)
    out: dict[str, Any] = {
        "frames": n,
        "threshold": model.threshold,
        "clean_flagged": float((clean_p > model.threshold).mean()),
        "profile": {},
        "kinds": {},
        "level_accuracy": {},
    }
    rng = seeds.stream(seed, seeds.DETECT_KINDS)
    for level in LEVELS[1:]:
        attacked = evaluation_frames(data, level, seed=seed, frames=frames, attacks=profile)
        images = [attacked[i]["degraded"].numpy().transpose(1, 2, 0) for i in range(n)]
        p, est = scores(images)
        out["profile"][level] = auroc(clean_p, p)
        out["level_accuracy"][level] = float((est == level).mean())
        out["kinds"][level] = {
            kind: auroc(clean_p, scores([attack.apply(im, rng) for im in cleans])[0])
            for kind, attack in attack_kinds(level, profile).items()
        }
    out["level_accuracy"][0] = float((clean_level == 0).mean())
    return out


def format_detection(report: dict[str, Any]) -> str:
    """The detection section of table.md."""
    kinds = list(next(iter(report["kinds"].values())))
    lines = [
        f"## Attack detection ({report['frames']} test frames per level; "
        f"{100 * report['clean_flagged']:.1f}% of clean frames flagged, "
        f"at P(attacked) > {report['threshold']:.3f})",
        "",
        "AUROC clean vs attacked, for the profile's own attacks and for each kind of attack alone.",
        "",
        "| level | profile | " + " | ".join(kinds) + " | level accuracy |",
        "|---|---|" + "---|" * len(kinds) + "---|",
    ]
    for level, value in report["profile"].items():
        row = " | ".join(f"{report['kinds'][level][k]:.3f}" for k in kinds)
        lines.append(f"| {level} | {value:.3f} | {row} | {report['level_accuracy'][level]:.2f} |")
    return "\n".join(lines) + "\n"
