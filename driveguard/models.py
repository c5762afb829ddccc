"""The DriveGuard restorers: AE, SCAE and STAE, built by name.

All are fully convolutional stacks of depthwise-separable convolution + BatchNorm + ReLU:
4 encoder layers (each halves the resolution) and 4 decoder layers (each doubles it first),
then a 1x1 convolution to RGB and a sigmoid. Inputs need sides divisible by 16. The first
layer's depthwise convolution has `stem` filters per RGB channel (8; 1 in runs from before
2026-12-21).

SCAE adds the paper's two concatenation skips, joined at equal resolution:
- encoder layer 3 (1/8 resolution) is concatenated to the input of decoder layer 2;
- encoder layer 1 (1/2 resolution) is concatenated to the output of decoder layer 3,
  i.e. to the input of decoder layer 4.
STAE adds a second stream that encodes the previous frame through its own copies of the
first two encoder layers; its output is concatenated to the current stream's before encoder
layer 3. The layer-1 skip comes from the current frame only.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn import functional as F
from torch.utils.flop_counter import FlopCounterMode

CHANNELS = (24, 48, 96, 192)
# depthwise filters per RGB channel in the first layer(s) (`stem`): with 1, a frame's first
# layer keeps 3 numbers per 2x2 block of pixels and no later layer can give the detail back
STEM = 8


class SeparableConv(nn.Module):
    """Depthwise 3x3 (with stride and dilation), pointwise 1x1, BatchNorm, ReLU.

    `multiplier` is the depthwise filters per input channel (Keras' depth_multiplier).
    """

    def __init__(
        self, in_chs: int, out_chs: int, stride: int = 1, dilation: int = 1, multiplier: int = 1
    ) -> None:
        super().__init__()
        mid = in_chs * multiplier
        self.depthwise = nn.Conv2d(
            in_chs, mid, 3, stride=stride, padding=dilation, dilation=dilation, groups=in_chs, bias=False
        )
        self.pointwise = nn.Conv2d(mid, out_chs, 1, bias=False)
        self.norm = nn.BatchNorm2d(out_chs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.norm(self.pointwise(self.depthwise(x))), inplace=True)


class Up(nn.Module):
    """A decoder layer: upsample x2 (nearest), then a separable convolution."""

    def __init__(self, in_chs: int, out_chs: int) -> None:
        super().__init__()
        self.conv = SeparableConv(in_chs, out_chs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(F.interpolate(x, scale_factor=2.0, mode="nearest"))


class AE(nn.Module):
    """The plain autoencoder; `skips` and `temporal` turn it into SCAE and STAE."""

    skips = False
    temporal = False

    def __init__(self, channels: tuple[int, int, int, int] = CHANNELS, stem: int = STEM) -> None:
        super().__init__()
        c1, c2, c3, c4 = channels
        self.channels = tuple(channels)
        self.stem = stem
        self.enc1 = SeparableConv(3, c1, stride=2, multiplier=stem)
        self.enc2 = SeparableConv(c1, c2, stride=2)
        self.enc3 = SeparableConv(c2 * (2 if self.temporal else 1), c3, stride=2)
        self.enc4 = SeparableConv(c3, c4, stride=2)
        self.dec1 = Up(c4, c3)
        self.dec2 = Up(c3 * (2 if self.skips else 1), c2)
        self.dec3 = Up(c2, c1)
        self.dec4 = Up(c1 * (2 if self.skips else 1), c1)
        self.head = nn.Conv2d(c1, 3, 1)
        if self.temporal:
            self.prev1 = SeparableConv(3, c1, stride=2, multiplier=stem)
            self.prev2 = SeparableConv(c1, c2, stride=2)

    def forward(self, x: torch.Tensor, previous: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, 3, H, W) in [0, 1] -> restored (B, 3, H, W); STAE also takes the previous frame."""
        if x.shape[-1] % 16 or x.shape[-2] % 16:
            raise ValueError(f"image sides must be divisible by 16, got {tuple(x.shape[-2:])}")
        if self.temporal and previous is None:
            raise ValueError(f"{type(self).__name__} needs the previous frame")
        if not self.temporal and previous is not None:
            raise ValueError(f"{type(self).__name__} does not take a previous frame")
        return torch.sigmoid(self.head(self.dec4(self.features(x, previous))))

    def features(self, x: torch.Tensor, previous: torch.Tensor | None = None) -> torch.Tensor:
        """Everything before the last decoder layer: its input, at half the frame's resolution."""
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        if self.temporal:
            e2 = torch.cat([e2, self.prev2(self.prev1(previous))], dim=1)
        e3 = self.enc3(e2)
        d = self.dec1(self.enc4(e3))
        d = self.dec2(torch.cat([d, e3], dim=1) if self.skips else d)
        d = self.dec3(d)
        return torch.cat([d, e1], dim=1) if self.skips else d


class SCAE(AE):
    """AE with the two concatenation skips."""

    skips = True


class STAE(SCAE):
    """SCAE with a previous-frame stream joined before encoder layer 3."""

    temporal = True


MODELS: dict[str, type[AE]] = {"ae": AE, "scae": SCAE, "stae": STAE}

# A 3x3 tap at offset -1, 0, +1 of a nearest x2 upsampled map reads this offset of the
# low-resolution map, for an output row (or column) of parity 0 and of parity 1.
_PHASE_OFFSETS = ((-1, 0, 0), (0, 0, 1))


class PhaseTail(nn.Module):
    """The last decoder layer and the head, sigmoid(head(dec4(z))), computed at z's resolution.

    dec4 upsamples z x2 (nearest), then runs a depthwise 3x3. Each of the four output pixels
    that one input pixel becomes (its phase: row and column parity) sees that input through a
    fixed 3x3 kernel of its own, the sum of the original taps that land on each input pixel.
    So the depthwise, pointwise (BatchNorm folded in), ReLU and head convolutions run once per
    phase at half the output's resolution, and one pixel shuffle interleaves the four RGB
    results: the same function, without the full-resolution upsampled and depthwise maps that
    cost ONNX Runtime most of a frame (a layout change around a concatenation, a resize).
    """

    def __init__(self, layer: SeparableConv, head: nn.Conv2d) -> None:
        super().__init__()
        norm = layer.norm
        scale = (norm.weight / torch.sqrt(norm.running_var + norm.eps)).detach()
        weight = layer.depthwise.weight.detach()
        chs = layer.depthwise.in_channels
        self.depthwise = nn.ModuleList()
        for rows in _PHASE_OFFSETS:
            for cols in _PHASE_OFFSETS:
                kernel = torch.zeros_like(weight)
                for ky, dy in enumerate(rows):
                    for kx, dx in enumerate(cols):
                        kernel[:, :, dy + 1, dx + 1] += weight[:, :, ky, kx]
                conv = nn.Conv2d(chs, chs, 3, padding=1, groups=chs, bias=False)
                conv.weight.data.copy_(kernel)
                self.depthwise.append(conv)
        self.pointwise = nn.Conv2d(chs, layer.pointwise.out_channels, 1)
        self.pointwise.weight.data.copy_(layer.pointwise.weight.detach() * scale[:, None, None, None])
        self.pointwise.bias.data.copy_((norm.bias - norm.running_mean * scale).detach())
        self.head = head
        # the pixel shuffle as a transposed convolution of stride 2 whose 2x2 kernels pick one
        # phase each: the same numbers (each output is one input times 1), and ONNX Runtime
        # runs it in a quarter of the time of its DepthToSpace (0.3 against 1-1.5 ms a frame)
        # (input channel c * 4 + phase, 1, row parity, column parity), for each of the 3 colours
        interleave = torch.eye(4).reshape(4, 1, 2, 2).repeat(3, 1, 1, 1)
        self.register_buffer("interleave", interleave.to(head.weight.device), persistent=False)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        phases = [self.head(F.relu(self.pointwise(dw(z)))) for dw in self.depthwise]
        # (B, 3, 4, h, w) -> (B, 12, h, w), channel-major as a pixel shuffle reads it
        stacked = torch.stack(phases, dim=2).flatten(1, 2)
        return torch.sigmoid(F.conv_transpose2d(stacked, self.interleave, stride=2, groups=3))


def fused_conv(layer: SeparableConv) -> nn.Sequential:
    """An eval-mode SeparableConv as one ordinary convolution (BatchNorm folded in) and ReLU:
    nothing non-linear lies between its depthwise and pointwise convolutions. Cheaper only
    where the input has few channels, as the RGB frame at the first layer."""
    dw, pw, norm = layer.depthwise, layer.pointwise, layer.norm
    scale = (norm.weight / torch.sqrt(norm.running_var + norm.eps)).detach()
    # (out, mid, 3, 3): pointwise weight times depthwise filter; filter j reads input j // multiplier
    per_filter = pw.weight.detach()[:, :, 0, 0, None, None] * dw.weight.detach()[None, :, 0]
    weight = per_filter.unflatten(1, (dw.in_channels, -1)).sum(2) * scale[:, None, None, None]
    conv = nn.Conv2d(
        dw.in_channels, pw.out_channels, 3, stride=dw.stride, padding=dw.padding, dilation=dw.dilation
    )
    conv.weight.data.copy_(weight)
    conv.bias.data.copy_((norm.bias - norm.running_mean * scale).detach())
    return nn.Sequential(conv, nn.ReLU(inplace=True)).to(weight.device)


class InferenceGraph(nn.Module):
    """An eval-mode restorer rewritten for inference engines: the same outputs (to float
    rounding), with its last layer and head as a PhaseTail and its first layer(s) as one
    ordinary convolution each. `driveguard export` writes this."""

    def __init__(self, model: AE) -> None:
        super().__init__()
        self.model = copy.deepcopy(model).eval()  # the caller's model keeps its layers
        self.model.enc1 = fused_conv(model.enc1)
        if model.temporal:
            self.model.prev1 = fused_conv(model.prev1)
        self.temporal = model.temporal
        self.tail = PhaseTail(model.dec4.conv, model.head).to(model.head.weight.device)

    def forward(self, x: torch.Tensor, previous: torch.Tensor | None = None) -> torch.Tensor:
        return self.tail(self.model.features(x, previous))


def get_model(name: str, **config) -> AE:
    """Build a model by name: ae, scae or stae."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; valid: {', '.join(MODELS)}")
    return MODELS[name](**config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def multiply_adds(model: AE, width: int = 512, height: int = 256) -> int:
    """Multiply-adds of one forward pass at width x height (torch's FLOP counter / 2)."""
    x = torch.zeros(1, 3, height, width)
    was_training = model.training
    model.eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(x, x if model.temporal else None)
    model.train(was_training)
    return counter.get_total_flops() // 2
