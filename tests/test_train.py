"""Training: determinism across a resume, checkpoints, and bad input."""

from __future__ import annotations

import socket
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from driveguard import checkpoint, seeds
from driveguard.cli import main
from driveguard.data import Augment, RestorationFrames, _photometric
from driveguard.loop import LAST, LOG
from driveguard.models import get_model
from driveguard.train import (
    StepSampler,
    TrainConfig,
    ValidationFrames,
    config_from_checkpoint,
    learning_rate,
    load_restorer,
    step_batches,
    train,
    validate,
)


@pytest.fixture(scope="module")
def data(synthetic_dataset, tmp_path_factory):
    return synthetic_dataset(
        tmp_path_factory.mktemp("ds"), {"train": ["town01"], "val": ["town02"], "test": ["town03"]}
    )


def _cfg(data, out, **kw):
    return TrainConfig(
        data=str(data),
        out=str(out),
        model=kw.pop("model", "stae"),
        batch_size=2,
        crop=kw.pop("crop", (64, 32)),
        val_frames=2,
        device="cpu",
        workers=kw.pop("workers", 0),
        **kw,
    )


def test_two_steps_then_resume_for_two_equals_four_steps(data, tmp_path):
    # the cosine schedule over 4 steps, the resumed half made ahead by a worker process
    train(_cfg(data, tmp_path / "a", max_steps=2, epochs=2), progress=False)
    train(_cfg(data, tmp_path / "a", max_steps=4, epochs=2, workers=1), resume=True, progress=False)
    train(_cfg(data, tmp_path / "b", max_steps=4, epochs=2), progress=False)
    a = checkpoint.load(tmp_path / "a" / LAST)
    b = checkpoint.load(tmp_path / "b" / LAST)
    assert a["step"] == b["step"] == 4
    for key, value in b["model"].items():
        assert torch.equal(a["model"][key], value), key
    log = (tmp_path / "a" / LOG).read_text()
    assert log.count("\n") == 5 and log == (tmp_path / "b" / LOG).read_text().replace("/b/", "/a/")
    assert a["config"]["schedule"] == "cosine" and a["config"]["attacks"] == "paper"


def test_batches_made_by_workers_or_threads_are_the_batches_made_one_by_one(data):
    frames = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True, seed=1)
    # steps 1-5, crossing into epoch 2, the last of whole frames (the finish)
    sampler = StepSampler(1, 1, 6, 2, len(frames), 2, finish_from=5)
    one_by_one = list(step_batches(frames, sampler, 0, threads=1))
    assert [tuple(b["clean"].shape[2:]) for b in one_by_one] == [(32, 64)] * 4 + [
        (frames.size[1], frames.size[0])
    ]
    for made in (step_batches(frames, sampler, 0, threads=3), step_batches(frames, sampler, 2)):
        made = list(made)
        assert len(made) == 5
        for x, y in zip(one_by_one, made):
            assert all(torch.equal(x[k], y[k]) for k in x)
    assert frames.crop == (64, 32)  # a whole-frame sample leaves the data's crop alone
    assert not torch.equal(one_by_one[0]["degraded"], one_by_one[2]["degraded"])


def test_the_finish_steps_are_whole_frames_of_their_own_batch_size_and_resume_exactly(data, tmp_path):
    frames = RestorationFrames(data, "train", temporal=True, crop=(32, 16), augment=True, seed=1)
    # steps 0-3 of 2 per epoch: two steps of crops, then two of the whole-frame finish
    sampler = StepSampler(1, 0, 4, 2, len(frames), 2, finish_from=2, finish_batch_size=1)
    batches = list(step_batches(frames, sampler, 0))
    assert [tuple(b["clean"].shape) for b in batches] == [(2, 3, 16, 32)] * 2 + [(1, 3, 32, 64)] * 2
    ahead = list(step_batches(frames, sampler, 1))
    assert all(torch.equal(x[k], y[k]) for x, y in zip(batches, ahead) for k in x)
    # one epoch of crops then one of the finish, cut after 3 steps and resumed
    finish = dict(epochs=1, finish_epochs=1, finish_batch_size=1, crop=(32, 16))
    train(_cfg(data, tmp_path / "a", max_steps=3, **finish), progress=False)
    train(_cfg(data, tmp_path / "a", **finish), resume=True, progress=False)
    train(_cfg(data, tmp_path / "b", **finish), progress=False)
    a, b = (checkpoint.load(tmp_path / run / LAST) for run in "ab")
    steps_per_epoch = len(RestorationFrames(data, "train", temporal=True)) // 2
    assert a["step"] == b["step"] == 2 * steps_per_epoch and a["config"]["finish_epochs"] == 1
    assert all(torch.equal(a["model"][k], v) for k, v in b["model"].items())


def test_a_finished_run_given_a_finish_goes_on_with_the_norms_statistics_kept(data, tmp_path):
    train(_cfg(data, tmp_path / "run", epochs=1, crop=(32, 16)), progress=False)
    before = checkpoint.load(tmp_path / "run" / LAST)
    train(_cfg(data, tmp_path / "run", epochs=1, finish_epochs=1, crop=(32, 16)), resume=True, progress=False)
    after = checkpoint.load(tmp_path / "run" / LAST)
    assert after["step"] == 2 * before["step"] and after["config"]["finish_epochs"] == 1
    # the finish trains the weights but normalises by the running statistics, as inference does
    stats = [k for k in after["model"] if k.endswith(("running_mean", "running_var"))]
    assert stats and all(torch.equal(before["model"][k], after["model"][k]) for k in stats)
    weights = [k for k in after["model"] if k.endswith("weight")]
    assert all(not torch.equal(before["model"][k], after["model"][k]) for k in weights)


def test_the_finish_has_its_own_cosine_after_the_crops(data, tmp_path):
    cfg = _cfg(data, tmp_path, lr=1e-3, warmup=0.1, finish_lr=2e-4)
    lrs = [learning_rate(cfg, step, 100, crop_steps=80) for step in range(100)]
    assert lrs[7] == pytest.approx(1e-3) == max(lrs) and lrs[79] == pytest.approx(1e-5, rel=0.05)
    assert lrs[80] == pytest.approx(2e-4) and all(a > b for a, b in zip(lrs[81:], lrs[82:]))
    assert 2e-6 < lrs[-1] < 1e-5  # toward 1% of the finish's peak


def test_the_schedule_warms_up_peaks_and_decays_and_paper_is_constant(data, tmp_path):
    cfg = _cfg(data, tmp_path, lr=1e-3, warmup=0.1)
    lrs = [learning_rate(cfg, step, 100) for step in range(100)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3) == max(lrs)
    assert all(a > b for a, b in zip(lrs[10:], lrs[11:])) and lrs[-1] == pytest.approx(1e-5, rel=0.05)
    paper = _cfg(data, tmp_path, schedule="paper")
    assert paper.lr == 1e-4 and {learning_rate(paper, s, 100) for s in (0, 50, 99)} == {1e-4}
    assert _cfg(data, tmp_path).lr == 4e-3


def test_a_checkpoint_records_its_attack_profile(data, tmp_path):
    train(_cfg(data, tmp_path / "run", model="ae", max_steps=1, attacks="strong"), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    assert config_from_checkpoint(ckpt).attacks == "strong"
    # checkpoints from before profiles were trained under today's `strong`, at the paper's rate
    legacy = {"config": {k: v for k, v in ckpt["config"].items() if k not in ("attacks", "schedule")}}
    assert config_from_checkpoint(legacy).attacks == "strong"
    assert config_from_checkpoint(legacy).schedule == "paper"


def test_a_run_keeps_its_first_layer_and_one_saved_before_stem_loads_with_three_channels(data, tmp_path):
    train(_cfg(data, tmp_path / "run", max_steps=1, stem=2), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    assert ckpt["model_args"]["stem"] == 2 and config_from_checkpoint(ckpt).stem == 2
    # resuming without --stem goes on with the run's own first layer
    train(_cfg(data, tmp_path / "run", max_steps=2), resume=True, progress=False)
    assert checkpoint.load(tmp_path / "run" / LAST)["model"]["enc1.depthwise.weight"].shape[0] == 6
    # a run from before `stem`: no stem in its model_args or config, a 3-channel first layer
    old = tmp_path / "old"
    old.mkdir()
    model = get_model("stae", stem=1)
    legacy = {
        **ckpt,
        "model": model.state_dict(),
        "model_args": {"channels": list(model.channels)},
        "config": {k: v for k, v in ckpt["config"].items() if k != "stem"},
    }
    checkpoint.save(legacy, old / LAST)
    _, restorer, _ = load_restorer(old)
    assert restorer.stem == 1 and restorer.enc1.depthwise.out_channels == 3
    assert config_from_checkpoint(legacy).stem == 1


def test_a_run_of_other_widths_keeps_them_and_one_saved_before_channels_reads_its_model(data, tmp_path):
    train(_cfg(data, tmp_path / "run", max_steps=1, channels=(8, 16, 24, 32)), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    assert ckpt["model_args"]["channels"] == [8, 16, 24, 32]
    assert config_from_checkpoint(ckpt).channels == (8, 16, 24, 32)
    _, restorer, _ = load_restorer(tmp_path / "run")
    assert restorer.channels == (8, 16, 24, 32) and restorer.head.in_channels == 8
    # resuming without --channels goes on at the run's own widths
    train(_cfg(data, tmp_path / "run", max_steps=2), resume=True, progress=False)
    assert checkpoint.load(tmp_path / "run" / LAST)["model"]["enc4.pointwise.weight"].shape[0] == 32
    # a run from before `channels` was a setting: its config has none, its model_args say
    legacy = {**ckpt, "config": {k: v for k, v in ckpt["config"].items() if k != "channels"}}
    assert config_from_checkpoint(legacy).channels == (8, 16, 24, 32)


def test_a_run_with_a_clean_weight_saves_it_trains_by_it_and_is_named_by_it(data, tmp_path):
    train(_cfg(data, tmp_path / "run", max_steps=4, clean_weight=3.0), progress=False)
    train(_cfg(data, tmp_path / "alike", max_steps=4), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    alike = checkpoint.load(tmp_path / "alike" / LAST)["model"]
    assert any(not torch.equal(value, alike[key]) for key, value in ckpt["model"].items())
    assert config_from_checkpoint(ckpt).clean_weight == 3.0
    assert load_restorer(tmp_path / "run")[0] == "STAE(SSIM-MSE, clean x3)"
    legacy = {"config": {k: v for k, v in ckpt["config"].items() if k != "clean_weight"}}
    assert config_from_checkpoint(legacy).clean_weight == 1.0  # runs from before --clean-weight


def test_a_run_with_the_block_or_chroma_term_saves_it_and_is_named_by_it(data, tmp_path):
    train(_cfg(data, tmp_path / "run", max_steps=1, block_mse=4.0), progress=False)
    assert config_from_checkpoint(checkpoint.load(tmp_path / "run" / LAST)).block_mse == 4.0
    assert load_restorer(tmp_path / "run")[0] == "STAE(SSIM-MSE + 4 block-MSE)"
    train(_cfg(data, tmp_path / "plain", max_steps=1), progress=False)
    assert load_restorer(tmp_path / "plain")[0] == "STAE(SSIM-MSE)"
    train(_cfg(data, tmp_path / "chroma", max_steps=1, chroma=2.0, relative_chroma=1.5), progress=False)
    ckpt = checkpoint.load(tmp_path / "chroma" / LAST)
    assert (config_from_checkpoint(ckpt).chroma, config_from_checkpoint(ckpt).relative_chroma) == (2.0, 1.5)
    assert load_restorer(tmp_path / "chroma")[0] == "STAE(SSIM-MSE + 2 chroma-MSE + 1.5 relative-chroma-MSE)"
    legacy = {"config": {k: v for k, v in ckpt["config"].items() if k not in ("chroma", "relative_chroma")}}
    assert config_from_checkpoint(legacy).chroma == 0.0  # runs from before --chroma
    assert config_from_checkpoint(legacy).relative_chroma == 0.0


def test_validation_frames_are_the_seeded_samples_made_once_and_only_the_model_changes(data):
    frames = ValidationFrames(str(data), True, 3, seed=0)
    seed = seeds.offset(0, seeds.TRAIN_VALIDATION)
    fresh = RestorationFrames(data, "val", temporal=True, level=2, seed=seed, limit=3)
    assert all(torch.equal(frames.samples[2][0][k], fresh[0][k]) for k in fresh[0])
    torch.manual_seed(0)
    a = validate(get_model("stae"), frames, torch.device("cpu"))
    torch.manual_seed(1)
    b = validate(get_model("stae"), frames, torch.device("cpu"))
    assert a["2"]["median_psnr"] == b["2"]["median_psnr"] and a["2"]["psnr"] != b["2"]["psnr"]
    assert a["0"]["median_psnr"] > a["4"]["median_psnr"]  # the median's figures per level, not one level's


def test_checkpoints_hold_what_resuming_needs_and_metrics_per_level(data, tmp_path):
    metrics = train(_cfg(data, tmp_path / "run", model="ae", max_steps=2), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    assert {"model", "optimizer", "model_name", "step", "config", "metrics", "best_val"} <= set(ckpt)
    assert ckpt["model_name"] == "ae" and (tmp_path / "run" / "best.pt").is_file()
    assert set(metrics) >= {"0", "1", "2", "3", "4", "mean_1_4"}
    assert metrics["0"]["median_psnr"] > metrics["4"]["median_psnr"]


def test_samples_are_seeded_and_pairs_come_from_one_episode(data):
    a = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True, seed=3)
    b = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True, seed=3)
    assert len(a) == 5  # frames 1..5 of one 6-frame episode
    sa, sb = a[2], b[2]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert set(sa) == {"clean", "degraded", "previous", "level"} and sa["clean"].shape == (3, 32, 64)
    a.set_epoch(1)
    assert not torch.equal(a[2]["degraded"], sb["degraded"])


def _levels(frames: RestorationFrames, epochs: int) -> list[int]:
    levels = []
    for epoch in range(epochs):
        frames.set_epoch(epoch)
        levels += [int(frames[i]["level"]) for i in range(len(frames))]
    return levels


def test_the_share_of_clean_samples_is_the_one_asked_and_a_checkpoint_keeps_it(data, tmp_path):
    def frames(clean):
        return RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True, clean=clean)

    assert set(_levels(frames(0.0), 8)) == {1, 2, 3, 4}
    assert set(_levels(frames(1.0), 4)) == {0}
    half, default = _levels(frames(0.5), 40), _levels(frames(0.25), 40)
    assert 0.4 < half.count(0) / len(half) < 0.6 and 0.15 < default.count(0) / len(default) < 0.35
    unset = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True)
    assert default == _levels(unset, 40)  # the default is 1 in 4
    train(_cfg(data, tmp_path / "run", model="ae", max_steps=1, clean=0.5), progress=False)
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    assert config_from_checkpoint(ckpt).clean == 0.5
    legacy = {"config": {k: v for k, v in ckpt["config"].items() if k != "clean"}}
    assert config_from_checkpoint(legacy).clean == 0.25  # runs from before --clean: 1 in 4


def test_the_saturation_range_and_hue_turn_are_the_ones_asked_and_a_checkpoint_keeps_them(data, tmp_path):
    def saturation(low, high):
        frames = RestorationFrames(
            data, "train", crop=(64, 32), augment=True, level=0, aug=Augment(saturation=(low, high))
        )
        clean = frames[0]["clean"].numpy().transpose(1, 2, 0)
        return float(cv2.cvtColor(np.ascontiguousarray(clean), cv2.COLOR_RGB2HSV)[..., 1].mean())

    assert saturation(1.5, 1.5) > 1.2 * saturation(1.0, 1.0) > 1.2 * 1.2 * saturation(0.6, 0.6)
    train(
        _cfg(data, tmp_path / "run", model="ae", max_steps=1, saturation=(0.9, 1.1), hue=30.0), progress=False
    )
    ckpt = checkpoint.load(tmp_path / "run" / LAST)
    saved = config_from_checkpoint(ckpt)
    assert saved.saturation == (0.9, 1.1) and saved.hue == 30.0
    legacy = config_from_checkpoint(
        {"config": {k: v for k, v in ckpt["config"].items() if k not in ("saturation", "hue")}}
    )
    assert legacy.saturation == (0.8, 1.2) and legacy.hue == 6.0  # runs from before --saturation and --hue


def _hue_ring() -> np.ndarray:
    """(1, 36, 3) float32 RGB: saturation and value 0.8 at every tenth degree of hue."""
    hsv = np.stack([np.arange(0, 360, 10), np.full(36, 0.8), np.full(36, 0.8)], axis=1)
    return cv2.cvtColor(hsv[None].astype(np.float32), cv2.COLOR_HSV2RGB)


def test_the_colour_augmentation_turns_every_hue_alike_and_keeps_blue_blue():
    ring = _hue_ring()
    still = Augment(hue_deg=0.0, saturation=(1, 1), value=(1, 1), gamma=(1, 1))
    (same,) = _photometric([ring], np.random.default_rng(0), still)
    assert np.abs(same - ring).max() < 1e-5  # blues and purples included (hues above 180 degrees)
    turn = Augment(hue_deg=20.0, saturation=(1, 1), value=(1, 1), gamma=(1, 1))
    for seed in range(5):
        out, twin = _photometric([ring, ring.copy()], np.random.default_rng(seed), turn)
        assert np.array_equal(out, twin)  # one change for every image of a sample
        before = cv2.cvtColor(ring, cv2.COLOR_RGB2HSV)[0, :, 0]
        after = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)[0, :, 0]
        shift = (after - before + 180.0) % 360.0 - 180.0  # signed, in degrees
        assert np.abs(shift - shift[0]).max() < 0.5 and abs(shift[0]) <= 20.0 + 1e-3


def test_bad_input_is_named(synthetic_dataset, data, tmp_path, capsys):
    cases = [
        (["--data", str(tmp_path / "nowhere")], "is not a dataset"),
        (["--data", str(data), "--model", "unet"], "unknown model 'unet'"),
        (["--data", str(data), "--loss", "l1"], "unknown loss 'l1'"),
        (["--data", str(data), "--crop", "128x64"], "crop 128x64 is larger than the frames (64x32)"),
        (["--data", str(data), "--attacks", "mild"], "unknown attack profile 'mild'; valid: paper, strong"),
        (["--data", str(data), "--schedule", "step"], "unknown schedule 'step'; valid: cosine, paper"),
        (["--data", str(data), "--precision", "fp8"], "unknown precision 'fp8'"),
        (["--data", str(data), "--warmup", "1.5"], "warmup must be a share of the steps"),
        (["--data", str(data), "--clean", "1"], "clean must be in [0, 1)"),
        (["--data", str(data), "--saturation", "1.2,0.8"], "saturation must be a range LO,HI with 0 < LO"),
        (["--data", str(data), "--hue", "200"], "hue must be a turn in degrees in [0, 180], got 200.0"),
        (["--data", str(data), "--block-mse", "-1"], "block_mse must be >= 0 (a weight; 0: none), got -1.0"),
        (["--data", str(data), "--chroma", "-1"], "chroma must be >= 0 (a weight; 0: none), got -1.0"),
        (["--data", str(data), "--relative-chroma", "-2"], "relative_chroma must be >= 0 (a weight"),
        (["--data", str(data), "--finish-batch-size", "16"], "finish_batch_size (16) must be at most"),
        (["--data", str(data), "--finish-lr", "0"], "finish_lr must be positive, got 0.0"),
    ]
    for args, message in cases:
        assert main(["train", *args, "--out", str(tmp_path / "r"), "-q", "--max-steps", "1"]) == 2
        assert message in capsys.readouterr().err
    no_val = synthetic_dataset(tmp_path / "noval", {"train": ["town01"], "val": [], "test": ["town02"]})
    assert main(["train", "--data", str(no_val), "--out", str(tmp_path / "r2"), "--crop", "64x32", "-q"]) == 2
    assert "split 'val'" in capsys.readouterr().err


def test_resuming_with_another_model_is_refused(data, tmp_path, capsys):
    train(_cfg(data, tmp_path / "run", model="ae", max_steps=1), progress=False)
    args = ["train", "--data", str(data), "--out", str(tmp_path / "run"), "--crop", "64x32", "-q"]
    assert main([*args, "--model", "scae", "--resume"]) == 2
    assert "holds a ae model, but this run asks for scae" in capsys.readouterr().err
    assert main([*args, "--model", "ae"]) == 2
    assert "pass --resume" in capsys.readouterr().err


def _free_port() -> int:
    """A TCP port no one listens on now (the OS picks it), for torchrun's rendezvous."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_two_processes_under_torchrun_train_on_cpu(data, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        str(_free_port()),
        "-m",
        "driveguard.cli",
        "train",
        "--data",
        str(data),
        "--out",
        str(out),
        "--model",
        "scae",
        "--crop",
        "64x32",
        "--batch-size",
        "4",
        "--max-steps",
        "2",
        "--val-frames",
        "1",
        "--device",
        "cpu",
        "-q",
    ]
    proc = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    ckpt = checkpoint.load(out / LAST)
    assert ckpt["step"] == 2 and ckpt["model_name"] == "scae"


def _cityscapes(root: Path) -> Path:
    """A tiny folder in Cityscapes' sequence layout: one city, one 3-frame snippet."""
    folder = root / "leftImg8bit_sequence" / "train" / "aachen"
    folder.mkdir(parents=True)
    for frame in (19, 20, 21):
        img = np.full((64, 128, 3), 40 * (frame - 18), np.uint8)
        cv2.imwrite(str(folder / f"aachen_000000_{frame:06d}_leftImg8bit.png"), img)
    return root


def test_cityscapes_frames_give_previous_frames_and_join_training(data, tmp_path):
    from driveguard.data import CityscapesFrames

    city = CityscapesFrames(_cityscapes(tmp_path / "cs"), "train", temporal=True, size=(64, 32))
    assert len(city) == 3
    assert city.previous_path(1).name == "aachen_000000_000019_leftImg8bit.png"
    assert city.previous_path(0) == city.paths[0]  # the snippet's first frame has none before it
    sample = city[1]
    assert sample["clean"].shape == (3, 32, 64) and "previous" in sample
    with pytest.raises(FileNotFoundError, match="leftImg8bit_sequence/val"):
        CityscapesFrames(tmp_path / "cs", "val")
    metrics = train(
        _cfg(data, tmp_path / "run", max_steps=2, cityscapes=str(tmp_path / "cs")), progress=False
    )
    assert "mean_1_4" in metrics


def test_training_reads_a_simdata_dataset_exported_as_cityscapes(data, tmp_path):
    from driveguard.data import CityscapesFrames
    from simdata.dataset.export import export

    export(data, tmp_path / "cs")
    city = CityscapesFrames(tmp_path / "cs", "train", temporal=True, size=(64, 32))
    assert len(city) == 6 and city.sequence
    assert city.previous_path(3).name == "town01_000000_000002_leftImg8bit.png"
    args = [
        "train",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "run"),
        "--cityscapes",
        str(tmp_path / "cs"),
    ]
    args += [
        "--max-steps",
        "1",
        "--batch-size",
        "2",
        "--crop",
        "64x32",
        "--val-frames",
        "1",
        "--workers",
        "0",
        "-q",
    ]
    assert main(args) == 0
    assert checkpoint.load(tmp_path / "run" / LAST)["step"] == 1


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(data, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    train(_cfg(data, out, epochs=1), progress=False)
    good = (out / LAST).read_bytes()
    steps = checkpoint.load(out / LAST)["step"]
    from driveguard import train as train_module

    real = train_module.get_loss

    def nan_after_one_step(name, *weights):
        loss_fn, calls = real(name, *weights), [0]

        def poisoned(x, y):
            calls[0] += 1
            return loss_fn(x, y) * (float("nan") if calls[0] > 1 else 1.0)

        return poisoned

    monkeypatch.setattr(train_module, "get_loss", nan_after_one_step)
    args = ["train", "--data", str(data), "--out", str(out), "--crop", "64x32", "--epochs", "3", "-q"]
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"the loss became nan at step {steps + 2}" in err
    assert f"{out / LAST} keeps the last good state (step {steps})" in err
    assert (out / LAST).read_bytes() == good
