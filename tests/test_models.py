"""The restorers: forward and backward at two sizes, the skips, and the temporal stream."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from driveguard.config import TrainConfig
from driveguard.losses import (
    SSIM_WEIGHT,
    block_mse,
    chroma_mse,
    clean_weighted,
    get_loss,
    relative_chroma_mse,
    ssim,
    ssim_mse_loss,
)
from driveguard.models import (
    CHANNELS,
    MODELS,
    STEM,
    InferenceGraph,
    count_parameters,
    get_model,
    multiply_adds,
)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("size", [(32, 64), (48, 96)])
def test_forward_and_backward_without_nan(name, size):
    torch.manual_seed(0)
    model = get_model(name)
    x = torch.rand(2, 3, *size)
    y = model(x, torch.rand(2, 3, *size) if model.temporal else None)
    assert y.shape == x.shape and 0 <= y.min().item() and y.max().item() <= 1
    loss = ssim_mse_loss(y, torch.rand_like(x))
    loss.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_stae_uses_the_previous_frame_and_ae_takes_none():
    torch.manual_seed(0)
    stae = get_model("stae").eval()
    x = torch.rand(1, 3, 32, 64)
    a = stae(x, torch.zeros_like(x))
    b = stae(x, torch.ones_like(x))
    assert not torch.allclose(a, b)
    with pytest.raises(ValueError, match="does not take a previous frame"):
        get_model("ae")(x, x)
    with pytest.raises(ValueError, match="needs the previous frame"):
        stae(x)


def test_the_first_layer_keeps_stem_filters_per_rgb_channel():
    assert TrainConfig(data="d", out="o").stem == STEM  # training builds what the models default to
    for stem in (1, STEM):
        model = get_model("stae", stem=stem)
        for layer in (model.enc1, model.prev1):
            assert layer.depthwise.out_channels == 3 * stem and layer.depthwise.groups == 3
        assert model(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)).shape == (1, 3, 32, 64)
    with pytest.raises(ValueError, match="stem must be >= 1, got 0"):
        TrainConfig(data="d", out="o", stem=0)


def test_the_widths_are_the_ones_asked_and_training_defaults_to_the_models():
    assert TrainConfig(data="d", out="o").channels == CHANNELS
    model = get_model("stae", channels=(8, 16, 24, 32))
    assert [model.enc1.pointwise.out_channels, model.enc4.pointwise.out_channels] == [8, 32]
    assert model.dec4.conv.depthwise.in_channels == 16  # decoder layer 3's 8 and encoder layer 1's skip
    assert model(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)).shape == (1, 3, 32, 64)
    for bad in ((8, 16, 24), (8, 0, 24, 32)):
        with pytest.raises(ValueError, match="channels must be 4 widths >= 1"):
            TrainConfig(data="d", out="o", channels=bad)


def test_info_counts_the_models_at_the_widths_asked(capsys):
    from driveguard.cli import main

    def parameters(*flags: str) -> dict[str, int]:
        assert main(["info", "--size", "64x32", *flags]) == 0
        rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
        return {row[0]: int(row[1].replace(",", "")) for row in rows}

    assert parameters()["stae"] == count_parameters(get_model("stae"))
    narrow = parameters("--channels", "8", "16", "24", "32")
    assert narrow == {name: count_parameters(get_model(name, channels=(8, 16, 24, 32))) for name in MODELS}


def test_skips_and_streams_add_parameters_and_work():
    counts = {name: count_parameters(get_model(name)) for name in MODELS}
    assert counts["ae"] < counts["scae"] < counts["stae"]
    assert multiply_adds(get_model("ae"), 64, 32) < multiply_adds(get_model("stae"), 64, 32)


def _reference_ssim(x: np.ndarray, y: np.ndarray) -> float:
    """SSIM as Wang et al. (2004) define it, written out with OpenCV: an 11x11 Gaussian of
    sigma 1.5, C1 = (0.01 L)^2, C2 = (0.03 L)^2, over the windows that fit in the image."""
    c1, c2, r = 0.01**2, 0.03**2, 5

    def blur(a):
        return cv2.GaussianBlur(a, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)[r:-r, r:-r]

    mx, my = blur(x), blur(y)
    vx, vy, cov = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
    return float(np.mean(((2 * mx * my + c1) * (2 * cov + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))))


def test_ssim_and_ssim_mse_match_their_definitions():
    # two flat images: only the luminance term is left, (2ab + C1) / (a^2 + b^2 + C1)
    a, b = torch.full((1, 3, 32, 32), 0.5), torch.full((1, 3, 32, 32), 0.25)
    flat = (2 * 0.5 * 0.25 + 1e-4) / (0.5**2 + 0.25**2 + 1e-4)
    assert float(ssim(a, b)) == pytest.approx(flat, abs=1e-5)
    assert float(ssim_mse_loss(a, b)) == pytest.approx(0.25**2 + SSIM_WEIGHT * (1 - flat), abs=1e-5)
    assert float(ssim(a, a)) == pytest.approx(1.0, abs=1e-6)
    # textured images, against the definition written out independently (per channel, then mean)
    rng = np.random.default_rng(1)
    x = rng.random((3, 40, 56), dtype=np.float32)
    y = np.clip(0.7 * x + 0.3 * rng.random((3, 40, 56), dtype=np.float32), 0, 1).astype(np.float32)
    expected = np.mean([_reference_ssim(x[c].astype(np.float64), y[c].astype(np.float64)) for c in range(3)])
    measured = float(ssim(torch.from_numpy(x)[None], torch.from_numpy(y)[None]))
    assert measured == pytest.approx(expected, abs=1e-5)


def test_block_mse_sees_a_flat_colour_cast_and_not_zero_mean_texture():
    clean = torch.rand(2, 3, 32, 48, generator=torch.Generator().manual_seed(0)) * 0.5 + 0.25
    cast = clean + torch.tensor([0.1, -0.05, 0.0]).view(1, 3, 1, 1)  # a colour cast
    assert float(block_mse(cast, clean)) == pytest.approx((0.1**2 + 0.05**2) / 3, rel=1e-4)
    checker = (torch.arange(32).view(-1, 1) + torch.arange(48)) % 2 * 0.2 - 0.1  # zero mean per 8x8 block
    textured = clean + checker
    assert float(block_mse(textured, clean)) < 1e-10 < float(torch.mean((textured - clean) ** 2))
    # added to the loss with its weight; weight 0 is the loss alone
    assert get_loss("ssim-mse", 0.0) is ssim_mse_loss
    added = get_loss("ssim-mse", 5.0)(cast, clean) - ssim_mse_loss(cast, clean)
    assert float(added) == pytest.approx(5.0 * float(block_mse(cast, clean)), rel=1e-4)


def test_chroma_mse_sees_a_greyed_colour_and_not_a_change_of_brightness():
    clean = torch.rand(2, 3, 16, 24, generator=torch.Generator().manual_seed(0)) * 0.5 + 0.25
    brighter = clean + 0.1  # the same colour, lighter
    assert float(chroma_mse(brighter, clean)) < 1e-12 < float(torch.mean((brighter - clean) ** 2))
    grey = clean.mean(dim=1, keepdim=True)
    greyed = grey + 0.5 * (clean - grey)  # half the colour gone
    expected = float(torch.mean((0.5 * (clean - grey)) ** 2))
    assert float(chroma_mse(greyed, clean)) == pytest.approx(expected, rel=1e-5)
    added = get_loss("ssim-mse", 0.0, 3.0)(greyed, clean) - ssim_mse_loss(greyed, clean)
    assert float(added) == pytest.approx(3.0 * expected, rel=1e-4)


def test_clean_weighted_counts_a_clean_sample_as_weight_attacked_ones():
    gen = torch.Generator().manual_seed(0)
    y = torch.rand(4, 3, 16, 24, generator=gen)
    clean = torch.tensor([True, False, False, True])
    noise = torch.tensor([0.02, 0.3, 0.3, 0.02]).view(4, 1, 1, 1)  # the clean ones restored better
    x = (y + noise * torch.randn(4, 3, 16, 24, generator=gen)).clamp(0, 1)
    per_sample = [float(ssim_mse_loss(x[i : i + 1], y[i : i + 1])) for i in range(4)]
    weights = [3.0 if c else 1.0 for c in clean]
    expected = sum(w * v for w, v in zip(weights, per_sample)) / sum(weights)
    got = clean_weighted(ssim_mse_loss, x, y, clean, 3.0)
    assert float(got) == pytest.approx(expected, rel=1e-5)
    assert float(got) != pytest.approx(float(ssim_mse_loss(x, y)), rel=1e-3)
    # weight 1, or a batch all clean or all attacked, is the loss of the whole batch
    for mask, weight in (
        (clean, 1.0),
        (torch.ones(4, dtype=torch.bool), 3.0),
        (torch.zeros(4, dtype=torch.bool), 3.0),
    ):
        assert torch.equal(clean_weighted(ssim_mse_loss, x, y, mask, weight), ssim_mse_loss(x, y))
    with pytest.raises(ValueError, match="clean_weight must be > 0"):
        TrainConfig(data="d", out="o", clean_weight=0.0)


def test_relative_chroma_mse_weighs_a_dark_region_s_colour_as_a_bright_one_s():
    def flat(rgb):  # one colour over a 16x24 frame
        return torch.tensor(rgb).view(1, 3, 1, 1).expand(1, 3, 16, 24).contiguous()

    def half_greyed(image):
        grey = image.mean(dim=1, keepdim=True)
        return grey + 0.5 * (image - grey)

    dark, bright = flat([0.14, 0.10, 0.06]), flat([0.70, 0.50, 0.30])  # one hue, a fifth of the light
    # the absolute chroma error of the dark region is 25 times smaller, the relative one nearly equal
    assert float(chroma_mse(half_greyed(bright), bright)) == pytest.approx(
        25 * float(chroma_mse(half_greyed(dark), dark)), rel=1e-4
    )
    rel_dark = float(relative_chroma_mse(half_greyed(dark), dark))
    rel_bright = float(relative_chroma_mse(half_greyed(bright), bright))
    assert 0.5 * rel_bright < rel_dark < rel_bright
    # brightness alone is no error; added to the loss with its weight
    assert float(relative_chroma_mse(flat([0.3, 0.3, 0.3]), flat([0.6, 0.6, 0.6]))) == 0.0
    greyed = half_greyed(dark)
    added = get_loss("ssim-mse", 0.0, 0.0, 2.0)(greyed, dark) - ssim_mse_loss(greyed, dark)
    assert float(added) == pytest.approx(2.0 * rel_dark, rel=1e-4)


@pytest.mark.parametrize("name, message", [("vit", "unknown model 'vit'"), ("l1", "unknown loss 'l1'")])
def test_unknown_names_list_the_valid_ones(name, message):
    with pytest.raises(ValueError, match=message):
        get_model(name) if name == "vit" else get_loss(name)


def test_inputs_not_divisible_by_16_are_refused():
    with pytest.raises(ValueError, match="divisible by 16"):
        get_model("ae")(torch.rand(1, 3, 30, 64))


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("stem", [1, STEM])
def test_the_inference_graph_is_the_same_function(name, stem):
    torch.manual_seed(0)
    model = get_model(name, stem=stem)
    with torch.no_grad():  # BatchNorm statistics and affine parameters far from their defaults
        for norm in (m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)):
            norm.running_mean.uniform_(-0.3, 0.3)
            norm.running_var.uniform_(0.4, 2.5)
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.uniform_(-0.2, 0.2)
    model.eval()
    graph = InferenceGraph(model)
    # the first layer became one convolution in the graph's copy, not in the model
    assert graph.model.enc1[0].groups == 1 and model.enc1.depthwise.groups == 3
    for h, w in ((32, 64), (48, 96)):
        x, p = torch.rand(2, 3, h, w), torch.rand(2, 3, h, w)
        prev = p if model.temporal else None
        with torch.no_grad():
            expected, got = model(x, prev), graph(x, prev)
        assert got.shape == expected.shape
        assert (got - expected).abs().max() < 1e-5
        # and the frame's corners, where the upsampled map's zero padding must be matched
        assert (
            got[..., [0, -1], :][..., [0, -1]] - expected[..., [0, -1], :][..., [0, -1]]
        ).abs().max() < 1e-5
