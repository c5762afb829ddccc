"""Attack detection: AUROC by ranks, a detector that learns to tell attacked frames, the gated row."""

from __future__ import annotations

import itertools
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from driveguard import checkpoint
from driveguard.cli import main
from driveguard.detect import (
    DetectConfig,
    Detector,
    DetectorGraph,
    attack_kinds,
    auroc,
    load_detector,
    train_detector,
)
from driveguard.evaluate import evaluate


def _pairwise_auroc(clean, attacked) -> float:
    wins = [1.0 if a > c else 0.5 if a == c else 0.0 for c, a in itertools.product(clean, attacked)]
    return float(np.mean(wins))


def test_auroc_is_the_share_of_attacked_frames_that_outscore_clean_ones():
    rng = np.random.default_rng(0)
    for _ in range(20):
        clean, attacked = rng.integers(0, 6, 7).astype(float), rng.integers(2, 9, 5).astype(float)
        assert auroc(clean, attacked) == pytest.approx(_pairwise_auroc(clean, attacked))
    assert auroc(np.zeros(3), np.ones(4)) == 1.0 and auroc(np.ones(3), np.zeros(4)) == 0.0


def test_every_kind_of_attack_changes_the_frame_and_only_its_own_way():
    frame = np.full((32, 64, 3), 0.5, np.float32)
    rng = np.random.default_rng(0)
    for kind, attack in attack_kinds(3, "paper").items():
        out = attack.apply(frame, rng)
        assert np.abs(out - frame).max() > 0.05, kind
        if kind in ("hlines", "vlines", "stacked", "blank"):
            assert (out == frame).mean() > 0.5, kind  # an artifact alone leaves most pixels as they were


@pytest.fixture(scope="module")
def detector_run(tiny_runs, tmp_path_factory):

    root = tmp_path_factory.mktemp("detect")
    data = tiny_runs(root)
    cfg = DetectConfig(data=str(data), out=str(root / "det"), steps=250, batch_size=8, crop=(64, 32),
                       val_frames=3, device="cpu")  # fmt: skip
    metrics = train_detector(cfg, progress=False)
    return root, data, metrics


def test_the_detector_learns_to_tell_attacked_frames(detector_run):
    root, _, metrics = detector_run
    assert metrics["val_auroc"] > 0.9  # moving gradients: noise and lines stand out
    ckpt = checkpoint.load(root / "det" / "last.pt")
    assert ckpt["model_name"] == "detector" and ckpt["attacks"] == "paper" and ckpt["step"] == 250
    assert 0.5 <= ckpt["threshold"] < 1.0 and load_detector(root / "det").threshold == ckpt["threshold"]


def test_eval_with_a_detector_adds_gated_rows_and_auroc(detector_run):
    root, data, _ = detector_run
    report = evaluate(str(data), [str(root / "stae")], str(root / "seg"), str(root / "results"), frames=3,
                      device="cpu", detector=str(root / "det"))  # fmt: skip
    assert report["methods"][-1] == "STAE(SSIM-MSE) gated"
    gated, clean = report["per_level"]["STAE(SSIM-MSE) gated"][0], report["per_level"]["unguarded"][0]
    # the report scores the evaluation's own frames: the clean ones it flags are the ones the
    # gated row restores at level 0, the others pass unchanged
    detection = report["detection"]
    assert detection["frames"] == gated["frames"] == 3
    assert gated["unchanged_frames"] == 3 - round(detection["clean_flagged"] * 3)
    if gated["unchanged_frames"] == 3:
        assert gated["pixel_accuracy"] == clean["pixel_accuracy"] and gated["mse"] == 0
    assert set(report["detection"]["kinds"][2]) == {"gaussian", "speckle", "salt_pepper", "poisson",
                                                    "hlines", "vlines", "stacked", "blank"}  # fmt: skip
    for value in report["detection"]["profile"].values():
        assert 0.0 <= value <= 1.0
    table = (root / "results" / "table.md").read_text()
    assert "## Attack detection" in table and "| STAE(SSIM-MSE) gated |" in table
    assert "gated" not in (root / "results" / "findings.md").read_text()  # not a rival of STAE itself
    assert json.loads((root / "results" / "results.json").read_text())["detector"] == str(root / "det")


def test_a_restorer_checkpoint_is_not_a_detector(detector_run, capsys):
    root, data, _ = detector_run
    with pytest.raises(checkpoint.CheckpointError, match="is not a detector checkpoint"):
        load_detector(root / "stae")
    args = ["train-detect", "--data", str(data), "--out", str(root / "det"), "--steps", "1", "-q"]
    assert main(args) == 2
    assert "already holds a detector run" in capsys.readouterr().err


def test_the_detector_runs_at_any_frame_size():
    logit, levels = Detector().eval()(torch.rand(2, 3, 40, 72))
    assert logit.shape == (2,) and levels.shape == (2, 5)


def test_the_inference_graph_is_the_detector_with_its_first_layer_folded():
    torch.manual_seed(0)
    model = Detector().eval()
    for module in model.modules():  # BatchNorm statistics far from their defaults
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-1, 1)
            module.running_var.uniform_(0.5, 2)
            module.weight.data.uniform_(0.5, 1.5)
            module.bias.data.uniform_(-0.5, 0.5)
    model.features[0].weight.data[:, 3] *= 50  # so that the map of dead pixels weighs
    x = torch.from_numpy(_frames_with_dead_pixels(48, 96))
    lifted = x.clone()
    lifted[lifted == 0] = 1e-3  # the blank region no longer exactly black
    with torch.no_grad():
        graph = DetectorGraph(model)
        for frames in (x, lifted):
            (logit, levels), (graph_logit, graph_levels) = model(frames), graph(frames)
            assert torch.allclose(graph_logit, logit, atol=1e-5)
            assert torch.allclose(graph_levels, levels, atol=1e-5)
        assert (graph(lifted)[0][0] - graph(x)[0][0]).abs() > 1e-2  # the graph reads the map


def test_the_detector_sees_exactly_black_or_white_pixels_and_no_others():
    frame = torch.full((1, 3, 8, 8), 0.02)
    frame[..., 0, :2] = 0.0  # exactly black
    frame[..., 1, :2] = 1.0  # exactly white
    frame[:, 0, 2, :2] = 0.0  # black in one channel only: a colour, not a dead pixel
    frame[..., 3, :2] = 0.999  # nearly white
    ends = Detector.inputs(frame)[0, 3]
    assert ends[0, :2].eq(1).all() and ends[1, :2].eq(1).all()
    assert ends.sum() == 4 and torch.allclose(Detector.inputs(frame)[0, :3], frame[0] - 0.5)


def test_an_older_detector_is_named_with_the_fix(detector_run):
    root, _, _ = detector_run
    ckpt = checkpoint.load(root / "det" / "last.pt")
    old = root / "old-det"
    old.mkdir()
    torch.save({**ckpt, "arch": "detector-v1"}, old / "last.pt")
    with pytest.raises(checkpoint.CheckpointError, match=r"older detector \(detector-v1.*delete"):
        load_detector(old)


def _frames_with_dead_pixels(h: int, w: int, n: int = 3) -> np.ndarray:
    rng = np.random.default_rng(h)
    x = rng.random((n, 3, h, w), dtype=np.float32)
    x[0, :, 2:10, 4:20] = 0.0  # a blank region
    x[1, :, :, w // 2] = 1.0  # a stuck white column
    return x


def test_an_exported_detector_gives_what_torch_gives(detector_run, tmp_path):
    import onnxruntime as ort

    from driveguard.restore import OnnxDetector, TorchDetector, export

    root, _, _ = detector_run
    model = load_detector(root / "det")
    path = export(root / "det", tmp_path / "det.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for h, w in ((32, 64), (48, 96)):
        x = _frames_with_dead_pixels(h, w)
        with torch.inference_mode():
            logit, levels = model(torch.from_numpy(x))
        p, level_logits = session.run(None, {"frame": x})
        assert p.shape == (3,) and level_logits.shape == (3, 5)
        assert np.abs(p - torch.sigmoid(logit).numpy()).max() <= 1e-5
        assert np.abs(level_logits - levels.numpy()).max() <= 1e-4
    gate, torch_gate = OnnxDetector(path), TorchDetector(root / "det")
    assert gate.threshold == torch_gate.threshold == model.threshold
    for frame in _frames_with_dead_pixels(32, 64).transpose(0, 2, 3, 1):
        assert gate.probability(frame) == pytest.approx(torch_gate.probability(frame), abs=1e-5)
        assert gate(frame) == (gate.probability(frame) > gate.threshold)


def _detector_with_threshold(root, name: str, threshold: float):
    ckpt = checkpoint.load(root / "det" / "last.pt")
    (root / name).mkdir(exist_ok=True)
    torch.save({**ckpt, "threshold": threshold}, root / name / "last.pt")
    return root / name


def test_restore_with_a_detector_restores_only_the_frames_it_flags(detector_run, tmp_path, capsys):
    import cv2

    from driveguard.restore import export

    root, data, _ = detector_run
    never = _detector_with_threshold(root, "det-never", 1.0)  # P(attacked) is never above 1
    always = _detector_with_threshold(root, "det-always", -1.0)
    episode = data / "episodes" / "town03" / "ep000"
    args = ["restore", "--input", str(episode), "--run", str(root / "stae"), "-q"]
    outputs = {}
    for name, gate in (
        ("plain", None),
        ("never", never),
        ("always", export(always, tmp_path / "always.onnx")),
    ):
        out = tmp_path / name
        assert main([*args, "--out", str(out), *(["--detector", str(gate)] if gate else [])]) == 0
        report = json.loads(capsys.readouterr().out)
        outputs[name] = [cv2.imread(str(p)) for p in sorted(out.glob("*.png"))]
        if gate is not None:
            assert report["detector"]["flagged"] == (len(outputs[name]) if name == "always" else 0)
    inputs = [cv2.imread(str(p)) for p in sorted((episode / "rgb").glob("*.png"))]
    assert len(outputs["never"]) == len(inputs) > 0
    assert all(np.array_equal(a, b) for a, b in zip(outputs["never"], inputs))  # passed through
    assert all(np.array_equal(a, b) for a, b in zip(outputs["always"], outputs["plain"]))  # all restored
    assert not all(np.array_equal(a, b) for a, b in zip(outputs["plain"], inputs))


def test_a_detector_and_a_restorer_are_not_taken_for_each_other(detector_run, tmp_path, capsys):
    from driveguard.restore import export

    root, data, _ = detector_run
    det, stae = export(root / "det", tmp_path / "det.onnx"), export(root / "stae", tmp_path / "stae.onnx")
    episode = str(data / "episodes" / "town03" / "ep000")
    cases = [
        (["--onnx", str(det)], "is an attack detector, not a restorer"),
        (["--onnx", str(stae), "--detector", str(stae)], "is not a DriveGuard attack detector"),
        (["--onnx", str(stae), "--detector", str(root / "stae")], "is not a detector checkpoint"),
    ]
    for extra, message in cases:
        assert main(["restore", "--input", episode, "--out", str(tmp_path / "out"), "-q", *extra]) == 2
        assert message in capsys.readouterr().err, extra
        assert not (tmp_path / "out").exists(), extra


class _Still(gym.Env):
    """One fixed 64x32 frame as the observation, every step."""

    observation_space = gym.spaces.Box(0, 255, (32, 64, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.random.default_rng(0).integers(0, 256, (32, 64, 3), dtype=np.uint8), {}

    def step(self, action):
        return self.reset()[0], 0.0, False, False, {}


def test_a_guarded_environment_with_a_detector_restores_only_what_it_flags(detector_run):
    from gymnasium.utils.env_checker import check_env

    from driveguard.envs import AttackObservation, GuardObservation

    root, _, _ = detector_run
    for name, threshold in (("det-never", 1.0), ("det-always", -1.0)):
        gate = _detector_with_threshold(root, name, threshold)
        env = GuardObservation(AttackObservation(_Still(), level=3), run=root / "stae", detector=gate)
        check_env(env, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        for _ in range(3):
            assert np.array_equal(obs, env.seen) == (threshold > 0)  # passed through, or restored
            obs = env.step(0)[0]
        if threshold > 0:
            assert env.stream.flagged == 0
        else:
            assert env.stream.flagged >= 4  # the reset and three steps above, at least
