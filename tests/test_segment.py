"""The segmentation model: shapes, learning a tiny dataset, checkpoints and bad input."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch

from driveguard import checkpoint
from driveguard.cli import main
from driveguard.segment import SegConfig, SegNet, class_prior, load_segnet, predict, train_seg
from simdata import classes


@pytest.fixture(scope="module")
def data(synthetic_dataset, tmp_path_factory):

    return synthetic_dataset(
        tmp_path_factory.mktemp("ds"), {"train": ["town01"], "val": ["town02"], "test": ["town03"]}
    )


def test_logits_have_one_channel_per_class_at_full_resolution():
    model = SegNet().eval()
    out = model(torch.rand(2, 3, 32, 64))
    assert out.shape == (2, classes.N_CLASSES, 32, 64) and torch.isfinite(out).all()


def test_classify_reads_the_frame_and_its_mirror_alike_and_adds_the_prior():
    torch.manual_seed(0)
    model, x = SegNet(), torch.rand(1, 3, 32, 64)
    with torch.no_grad():
        for _ in range(30):  # BatchNorm statistics of its inputs: pixels then differ in class
            model(torch.rand(2, 3, 32, 64))
        model.eval()
        ids = model.classify(x)
        assert ids.shape == (1, 32, 64) and len(ids.unique()) > 1
        # the mirror image's reading is the frame's, mirrored; one pass alone is not
        assert torch.equal(model.classify(x.flip(-1)), ids.flip(-1))
        assert torch.equal(model.classify(x.flip(-1), (1.0,)), model.classify(x, (1.0,)).flip(-1))
        # the scales are read and averaged: one scale alone reads some pixels otherwise
        assert not torch.equal(model.classify(x, (1.0,)), ids)
        assert model.classify(torch.rand(1, 3, 20, 44), (0.5, 1.3)).shape == (1, 20, 44)
        assert not torch.equal(model(x.flip(-1)).argmax(1), model(x).argmax(1).flip(-1))
        model.prior[classes.ID["Sky"]] = 100.0
        assert (model.classify(x) == classes.ID["Sky"]).all()


def test_the_class_prior_takes_back_the_share_of_the_weights_asked_for():
    weights = torch.tensor([0.0, 4.0, 1.0, 0.25])
    assert torch.equal(class_prior(weights, 0.0), torch.zeros(4))
    assert torch.allclose(
        class_prior(weights, 1.0), torch.tensor([0.0, -np.log(4), 0.0, np.log(4)], dtype=torch.float32)
    )
    assert torch.allclose(class_prior(weights, 0.5), class_prior(weights, 1.0) / 2)
    with pytest.raises(ValueError, match=r"logit_adjust is a share .* in \[0, 1\], got 1.5"):
        SegConfig(data=".", out="s", logit_adjust=1.5)


def test_a_checkpoint_keeps_its_class_weights_and_an_older_one_has_them_counted_again(
    data, tmp_path, monkeypatch
):
    from driveguard import segment

    cpu = torch.device("cpu")
    cfg = SegConfig(data=str(data), out=str(tmp_path / "seg"), max_steps=1, batch_size=2, crop=(64, 32),
                    val_frames=1, logit_adjust=1.0, device="cpu")  # fmt: skip
    train_seg(cfg, progress=False)
    ckpt = checkpoint.load(tmp_path / "seg" / "best.pt")
    road = classes.ID["Road"]
    assert ckpt["class_weights"][road] == 1.0 and sum(ckpt["class_weights"]) == 1.0  # all pixels are Road
    weights = [0.0] * classes.N_CLASSES
    weights[road], weights[classes.ID["Sky"]] = 0.5, 2.0
    before = {key: value for key, value in ckpt.items() if key != "class_weights"}
    for folder, changed in (("given", {**ckpt, "class_weights": weights}), ("older", before)):
        (tmp_path / folder).mkdir()
        torch.save(changed, tmp_path / folder / "best.pt")
    prior = load_segnet(tmp_path / "given", cpu).prior
    assert prior[road] == pytest.approx(np.log(2)) and prior[classes.ID["Sky"]] == pytest.approx(-np.log(2))
    # an older checkpoint: its weights counted again from its training data, with no warning
    counted = []
    monkeypatch.setattr(segment, "class_weights", lambda frames, power: counted.append((frames.items, power))
                        or torch.tensor(weights))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.equal(load_segnet(tmp_path / "older", cpu).prior, prior)
    assert counted == [(segment.SegFrames(data, "train").items, cfg.balance)]
    older = checkpoint.load(tmp_path / "older" / "best.pt")
    older["config"]["data"] = str(tmp_path / "gone")
    torch.save(older, tmp_path / "older" / "best.pt")
    with pytest.warns(UserWarning, match="holds no class weights and its data is gone"):
        assert torch.equal(load_segnet(tmp_path / "older", cpu).prior, torch.zeros(classes.N_CLASSES))


def test_training_learns_the_tiny_dataset_and_checkpoints(data, tmp_path):
    metrics = train_seg(
        SegConfig(
            data=str(data),
            out=str(tmp_path / "seg"),
            max_steps=30,
            batch_size=2,
            crop=(64, 32),
            lr=5e-3,
            val_frames=3,
            device="cpu",
        ),
        progress=False,
    )
    assert metrics["pixel_accuracy"] > 0.9  # every pixel is Road in the synthetic frames
    model = load_segnet(tmp_path / "seg", torch.device("cpu"))
    labels = predict(model, np.zeros((32, 64, 3), np.uint8), torch.device("cpu"))
    assert labels.shape == (32, 64) and labels.dtype == np.uint8
    # a checkpoint of the model before the 1/4-resolution decoder is named, not half-loaded
    old = checkpoint.load(tmp_path / "seg" / "best.pt")
    del old["arch"]
    (tmp_path / "old").mkdir()
    torch.save(old, tmp_path / "old" / "best.pt")
    with pytest.raises(ValueError, match="older segmentation model .*train a new one"):
        load_segnet(tmp_path / "old", torch.device("cpu"))


def test_bad_input_is_named(data, tmp_path, capsys):
    assert main(["train-seg", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "s"), "-q"]) == 2
    assert "is not a dataset" in capsys.readouterr().err
    assert (
        main(["train-seg", "--data", str(data), "--out", str(tmp_path / "s"), "--crop", "128x64", "-q"]) == 2
    )
    assert "larger than the frames" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="no segmentation checkpoint"):
        load_segnet(tmp_path / "empty", torch.device("cpu"))


def test_quality_changes_are_seeded_and_only_under_training(data):
    from driveguard.segment import SegFrames, vary_quality

    rng_image = np.random.default_rng(0).integers(0, 256, (32, 64, 3), dtype=np.uint8)
    same = vary_quality(rng_image, np.random.default_rng(5), 1.0)
    assert np.array_equal(same, vary_quality(rng_image, np.random.default_rng(5), 1.0))
    assert same.shape == rng_image.shape and same.dtype == np.uint8
    assert not np.array_equal(same, rng_image)
    assert np.array_equal(vary_quality(rng_image, np.random.default_rng(5), 0.0), rng_image)
    # the training crops change; the labels, and the frames of evaluation, do not
    plain = SegFrames(data, "train", crop=(64, 32), augment=True, seed=1)
    varied = SegFrames(data, "train", crop=(64, 32), augment=True, seed=1, quality=1.0)
    a, b = plain[0], varied[0]
    assert torch.equal(a["labels"], b["labels"]) and not torch.equal(a["rgb"], b["rgb"])
    assert torch.equal(b["rgb"], varied[0]["rgb"])
    still = SegFrames(data, "val", quality=1.0)
    assert torch.equal(still[0]["rgb"], SegFrames(data, "val")[0]["rgb"])


def test_colour_changes_are_seeded_keep_brightness_turn_hue_a_little_and_only_under_training(data):
    import cv2

    from driveguard.segment import HUE_TURN_DEG, SATURATION_SCALE, SegFrames, vary_colour

    image = np.random.default_rng(0).integers(0, 256, (32, 64, 3), dtype=np.uint8)
    turned = vary_colour(image, np.random.default_rng(5), 1.0)
    assert np.array_equal(turned, vary_colour(image, np.random.default_rng(5), 1.0))
    assert turned.shape == image.shape and turned.dtype == np.uint8
    assert np.array_equal(vary_colour(image, np.random.default_rng(5), 0.0), image)
    # each pixel's value (its largest channel) stays; vivid pixels' hue turns by at most
    # HUE_TURN_DEG / 2 steps of OpenCV's 8-bit hue (HUE_TURN_DEG degrees) and their saturation
    # scales within SATURATION_SCALE, by a seeded amount
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV).astype(int)
    vivid = (hsv[..., 1] > 120) & (hsv[..., 2] > 120)
    hue_turns, saturation_scales = [], []
    for seed in range(12):
        t = vary_colour(image, np.random.default_rng(seed), 1.0)
        assert np.abs(t.max(axis=2).astype(int) - image.max(axis=2)).max() <= 2
        out = cv2.cvtColor(t, cv2.COLOR_RGB2HSV).astype(int)
        turn = (out[..., 0] - hsv[..., 0] + 90) % 180 - 90  # 8-bit hue: 2 degrees a step
        assert np.abs(turn[vivid]).max() <= HUE_TURN_DEG // 2 + 1
        hue_turns.append(np.median(turn[vivid]))
        unclipped = vivid & (out[..., 1] < 250)
        scale = np.median(out[..., 1][unclipped] / hsv[..., 1][unclipped])
        assert SATURATION_SCALE[0] - 0.02 <= scale <= SATURATION_SCALE[1] + 0.02
        saturation_scales.append(scale)
    assert len(set(hue_turns)) > 3 and max(saturation_scales) - min(saturation_scales) > 0.3
    plain = SegFrames(data, "train", crop=(64, 32), augment=True, seed=1)
    varied = SegFrames(data, "train", crop=(64, 32), augment=True, seed=1, colour=1.0)
    assert torch.equal(plain[0]["labels"], varied[0]["labels"])
    assert not torch.equal(plain[0]["rgb"], varied[0]["rgb"])
    still = SegFrames(data, "val", colour=1.0)
    assert torch.equal(still[0]["rgb"], SegFrames(data, "val")[0]["rgb"])


def test_zoomed_crops_keep_labels_and_pixels_together(data):
    from driveguard.segment import SegFrames

    # a frame of vertical stripes 8 px wide, each of its own class and grey level
    stripes = (np.arange(64) // 8 + 1).astype(np.uint8)
    labels = np.repeat(stripes[None], 32, axis=0)
    frame = {"labels": labels, "rgb": np.repeat((labels * 25)[..., None], 3, axis=2)}
    zoomed = SegFrames(data, "train", crop=(32, 16), augment=True, seed=1, zoom=2.0)
    zoomed.cache.load = lambda episode, i: frame
    widths = []
    for epoch in range(12):
        zoomed.set_epoch(epoch)
        sample = zoomed[0]
        rgb, lab = (sample["rgb"][1] * 255).round().numpy(), sample["labels"].numpy()
        assert rgb.shape == lab.shape == (16, 32)
        # each pixel's grey level is nearest to its class's (bilinear blends at stripe edges)
        assert np.mean(np.abs(rgb - lab * 25) <= 13) > 0.9
        edges = np.flatnonzero(np.diff(lab[0].astype(int))) + 1
        widths += np.diff(edges).tolist()  # the stripes whole in the crop
    # the stripes appear wider and narrower than the frame's 8 px
    assert max(widths) > 10 and min(widths) < 6


def test_a_narrower_model_trains_checkpoints_and_loads_with_its_channels(data, tmp_path):
    cfg = SegConfig(data=str(data), out=str(tmp_path / "seg"), max_steps=1, batch_size=2, crop=(64, 32),
                    channels=16, val_frames=1, device="cpu")  # fmt: skip
    train_seg(cfg, progress=False)
    model = load_segnet(tmp_path / "seg", torch.device("cpu"))
    assert model.classifier.in_channels == 16 and model.head.project[0].out_channels == 16
    assert model(torch.rand(1, 3, 32, 64)).shape == (1, classes.N_CLASSES, 32, 64)
    # resumed under the default channels, the run goes on with its own model's
    train_seg(dataclasses.replace(cfg, channels=SegConfig.channels, max_steps=2), resume=True, progress=False)
    ckpt = checkpoint.load(tmp_path / "seg" / "last.pt")
    assert ckpt["step"] == 2 and ckpt["config"]["channels"] == 16
    assert load_segnet(tmp_path / "seg", torch.device("cpu")).classifier.in_channels == 16
    with pytest.raises(ValueError, match="channels must be >= 8, got 4"):
        SegConfig(data=str(data), out=str(tmp_path / "s"), channels=4)


def test_a_resumed_run_keeps_its_own_settings_but_how_long_where_and_its_finish(data, tmp_path):
    cfg = SegConfig(data=str(data), out=str(tmp_path / "seg"), max_steps=1, batch_size=2, crop=(64, 32),
                    channels=16, lr=1e-3, quality=0.0, zoom=1.0, val_frames=1, device="cpu")  # fmt: skip
    train_seg(cfg, progress=False)
    # the command line's defaults, as `train-seg --resume` without the run's flags gives them
    again = SegConfig(data=str(data), out=str(tmp_path / "seg"), max_steps=2, finish_lr=1e-4, device="cpu")
    train_seg(again, resume=True, progress=False)
    saved = checkpoint.load(tmp_path / "seg" / "last.pt")["config"]
    assert saved["max_steps"] == 2 and saved["finish_lr"] == 1e-4
    assert (saved["batch_size"], tuple(saved["crop"]), saved["channels"]) == (2, (64, 32), 16)
    assert (saved["lr"], saved["quality"], saved["zoom"], saved["val_frames"]) == (1e-3, 0.0, 1.0, 1)


def test_train_seg_resume_keeps_the_runs_length_unless_the_command_line_names_one(data, tmp_path):
    run = tmp_path / "seg"
    args = ["train-seg", "--data", str(data), "--out", str(run), "--crop", "64x32", "--batch-size", "2",
            "--channels", "16", "--val-frames", "1", "--device", "cpu", "-q"]  # fmt: skip
    assert main([*args, "--max-steps", "1", "--finish-lr", "2e-4"]) == 0
    # `--resume` alone: the run is finished as planned (1 step), not taken to the default length
    assert main([*args, "--resume"]) == 0
    ckpt = checkpoint.load(run / "last.pt")
    assert ckpt["step"] == 1 and ckpt["config"]["max_steps"] == 1 and ckpt["config"]["finish_lr"] == 2e-4
    # naming a length lengthens it; what the command line does not name stays the run's own
    assert main([*args, "--resume", "--max-steps", "2"]) == 0
    ckpt = checkpoint.load(run / "last.pt")
    assert ckpt["step"] == 2 and ckpt["config"]["max_steps"] == 2 and ckpt["config"]["finish_lr"] == 2e-4


def test_a_zoom_under_1_is_refused(tmp_path):
    with pytest.raises(ValueError, match="zoom is the largest scale factor, at least 1"):
        SegConfig(data=str(tmp_path), out=str(tmp_path / "s"), zoom=0.5)


@pytest.mark.parametrize("name", ["quality", "colour"])
def test_a_probability_outside_0_1_is_refused(tmp_path, name):
    with pytest.raises(ValueError, match=rf"{name} is a probability, in \[0, 1\], got 1.5"):
        SegConfig(data=str(tmp_path), out=str(tmp_path / "s"), **{name: 1.5})


def test_the_finish_trains_on_whole_frames_and_resumes_exactly(data, tmp_path, monkeypatch):
    from driveguard import segment

    seen, step = [], segment._Segmenter.step

    def spy(self, batch, i, lr):
        seen.append((tuple(batch[0].shape), lr))
        return step(self, batch, i, lr)

    monkeypatch.setattr(segment._Segmenter, "step", spy)

    def cfg(out, finish):
        return SegConfig(data=str(data), out=str(out), epochs=1, batch_size=2, crop=(32, 16), val_frames=2,
                         finish_epochs=finish, finish_batch_size=1, finish_lr=1e-3, device="cpu")  # fmt: skip

    train_seg(cfg(tmp_path / "a", 0), progress=False)
    crop_steps = len(seen)
    assert crop_steps >= 2 and all(shape == (2, 3, 16, 32) for shape, _ in seen)
    # a finished run given a finish goes on with it, as a run trained with it from the start
    train_seg(cfg(tmp_path / "a", 1), resume=True, progress=False)
    assert len(seen) == 2 * crop_steps and all(shape == (1, 3, 32, 64) for shape, _ in seen[crop_steps:])
    assert seen[crop_steps][1] == 1e-3 and seen[-1][1] < 1e-3  # the finish's own cosine
    train_seg(cfg(tmp_path / "b", 1), progress=False)
    assert seen[2 * crop_steps :] == seen[: 2 * crop_steps]
    a, b = (checkpoint.load(tmp_path / run / "last.pt") for run in "ab")
    assert a["step"] == b["step"] == 2 * crop_steps
    for key, value in b["model"].items():
        assert torch.equal(a["model"][key], value), key


@pytest.mark.parametrize("norms", ["batch", "running"])
def test_a_finish_on_running_statistics_keeps_them_and_one_on_batches_updates_them(data, tmp_path, norms):
    def cfg(finish):
        return SegConfig(data=str(data), out=str(tmp_path / "s"), epochs=1, batch_size=2, crop=(32, 16),
                         val_frames=2, finish_epochs=finish, finish_norms=norms, device="cpu")  # fmt: skip

    train_seg(cfg(0), progress=False)
    before = checkpoint.load(tmp_path / "s" / "last.pt")["model"]
    train_seg(cfg(1), resume=True, progress=False)
    after = checkpoint.load(tmp_path / "s" / "last.pt")["model"]
    stats = [k for k in after if k.endswith("running_mean")]
    kept = [torch.equal(before[k], after[k]) for k in stats]
    assert stats and (all(kept) if norms == "running" else not any(kept))
    assert not torch.equal(before["classifier.weight"], after["classifier.weight"])


def test_a_negative_finish_or_one_of_more_frames_than_crops_is_refused(tmp_path):
    with pytest.raises(ValueError, match="finish_epochs must be >= 0, got -1"):
        SegConfig(data=str(tmp_path), out=str(tmp_path / "s"), finish_epochs=-1)
    with pytest.raises(ValueError, match=r"finish_batch_size \(9\) must be at most batch_size \(8\)"):
        SegConfig(data=str(tmp_path), out=str(tmp_path / "s"), finish_batch_size=9)
    with pytest.raises(ValueError, match="unknown finish_norms 'frozen'; valid: batch, running"):
        SegConfig(data=str(tmp_path), out=str(tmp_path / "s"), finish_norms="frozen")
