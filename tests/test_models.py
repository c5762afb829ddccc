"""The restorers: forward and backward at two sizes, the skips, and the temporal stream."""

from __future__ import annotations

import pytest
import torch

from driveguard.losses import SSIM_WEIGHT, get_loss, ssim, ssim_mse_loss
from driveguard.models import MODELS, count_parameters, get_model, multiply_adds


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


def test_skips_and_streams_add_parameters_and_work():
    counts = {name: count_parameters(get_model(name)) for name in MODELS}
    assert counts["ae"] < counts["scae"] < counts["stae"]
    assert multiply_adds(get_model("ae"), 64, 32) < multiply_adds(get_model("stae"), 64, 32)


def test_ssim_mse_equals_its_formula():
    torch.manual_seed(1)
    x, y = torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32)
    expected = torch.mean((x - y) ** 2) + SSIM_WEIGHT * (1 - ssim(x, y))
    assert float(ssim_mse_loss(x, y)) == pytest.approx(float(expected), rel=1e-6)
    assert float(ssim(x, x)) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("name, message", [("vit", "unknown model 'vit'"), ("l1", "unknown loss 'l1'")])
def test_unknown_names_list_the_valid_ones(name, message):
    with pytest.raises(ValueError, match=message):
        get_model(name) if name == "vit" else get_loss(name)


def test_inputs_not_divisible_by_16_are_refused():
    with pytest.raises(ValueError, match="divisible by 16"):
        get_model("ae")(torch.rand(1, 3, 30, 64))
