"""Checkpoints: read without running code, refused by name when broken, never half-written."""

from __future__ import annotations

import pathlib
import shutil

import pytest
import torch

from driveguard import checkpoint
from driveguard.cli import main
from driveguard.train import LAST


class _Planted:
    """An object whose unpickling creates a file: what a malicious checkpoint could do."""

    def __init__(self, target: pathlib.Path) -> None:
        self.target = target

    def __reduce__(self):
        return (pathlib.Path.touch, (self.target,))


@pytest.fixture(scope="module")
def runs(tiny_runs, tmp_path_factory):

    root = tmp_path_factory.mktemp("ckpt")
    return root, tiny_runs(root)


def _commands(data, bad_stae, bad_seg, good_stae, good_seg, out):
    """Every command that opens a checkpoint, each given one planted run."""
    ev = ["eval", "--data", str(data), "--frames", "1", "--out", str(out / "e")]
    resume = ["--data", str(data), "--crop", "64x32", "--resume", "-q", "--max-steps", "2"]
    episode = str(data / "episodes" / "town03" / "ep000")
    return {
        "eval (restorer)": (bad_stae, [*ev, "--runs", str(bad_stae), "--seg", str(good_seg)]),
        "eval (segmentation)": (bad_seg, [*ev, "--runs", str(good_stae), "--seg", str(bad_seg)]),
        "train --resume": (bad_stae, ["train", "--out", str(bad_stae), *resume]),
        "train-seg --resume": (bad_seg, ["train-seg", "--out", str(bad_seg), *resume]),
        "restore": (
            bad_stae,
            ["restore", "--run", str(bad_stae), "--input", episode, "--out", str(out / "r"), "-q"],
        ),
        "export": (bad_stae, ["export", "--run", str(bad_stae), "--out", str(out / "m.onnx")]),
    }


def test_a_checkpoint_that_would_run_code_is_refused_by_every_command(runs, tmp_path, capsys):
    root, data = runs
    planted = tmp_path / "planted-by-unpickling"
    bad_stae, bad_seg = tmp_path / "bad-stae", tmp_path / "bad-seg"
    for good, bad in ((root / "stae", bad_stae), (root / "seg", bad_seg)):
        shutil.copytree(good, bad)
        for name in ("best.pt", "last.pt"):
            ckpt = torch.load(bad / name, weights_only=True)
            ckpt["metrics"] = {"note": _Planted(planted)}
            torch.save(ckpt, bad / name)
    # the planted object works: an unsafe load creates the file
    torch.load(bad_stae / LAST, weights_only=False)
    assert planted.exists()
    planted.unlink()
    commands = _commands(data, bad_stae, bad_seg, root / "stae", root / "seg", tmp_path)
    for what, (bad, args) in commands.items():
        assert main(args) == 2, what
        err = capsys.readouterr().err
        assert "it was not loaded, since unpickling it could run code" in err, what
        assert str(bad) in err, what
        assert not planted.exists(), what


def test_a_truncated_checkpoint_is_named(runs, tmp_path, capsys):
    root, data = runs
    cut = tmp_path / "cut"
    shutil.copytree(root / "stae", cut)
    for name in ("best.pt", "last.pt"):
        raw = (cut / name).read_bytes()
        (cut / name).write_bytes(raw[: len(raw) // 2])
    args = ["eval", "--data", str(data), "--runs", str(cut), "--seg", str(root / "seg"), "--frames", "1"]
    assert main([*args, "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert f"{cut / 'best.pt'} is not a readable checkpoint" in err
    assert "Traceback" not in err


def test_a_checkpoint_of_another_model_is_named(runs, tmp_path, capsys):
    root, data = runs
    args = ["--data", str(data), "--out", str(tmp_path / "e"), "--frames", "1"]
    assert main(["eval", "--runs", str(root / "seg"), "--seg", str(root / "seg"), *args]) == 2
    assert "is not a restorer checkpoint (model 'segnet')" in capsys.readouterr().err
    assert main(["eval", "--runs", str(root / "stae"), "--seg", str(root / "stae"), *args]) == 2
    assert "is a stae checkpoint, not a segmentation model" in capsys.readouterr().err


def test_a_failing_write_leaves_the_previous_checkpoint_whole(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    checkpoint.save({"model": {"w": torch.ones(3)}, "model_name": "ae", "step": 1}, path)
    before = path.read_bytes()

    def failing_save(obj, f):
        pathlib.Path(f).write_bytes(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="No space left"):
        checkpoint.save({"model": {"w": torch.zeros(3)}, "model_name": "ae", "step": 2}, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    assert checkpoint.load(path)["step"] == 1
