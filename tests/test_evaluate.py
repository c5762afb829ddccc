"""Evaluation: every method at every level, in the paper's table layout, from checkpoints."""

from __future__ import annotations

import json

import pytest

from driveguard.cli import main
from driveguard.evaluate import evaluate
from driveguard.segment import SegConfig, train_seg
from driveguard.train import TrainConfig, train


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from test_train import _synthetic

    root = tmp_path_factory.mktemp("eval")
    data = _synthetic(root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]})
    train(
        TrainConfig(
            data=str(data),
            out=str(root / "stae"),
            model="stae",
            max_steps=2,
            batch_size=2,
            crop=(64, 32),
            val_frames=1,
            device="cpu",
        ),
        progress=False,
    )
    train_seg(
        SegConfig(
            data=str(data),
            out=str(root / "seg"),
            max_steps=5,
            batch_size=2,
            crop=(64, 32),
            val_frames=2,
            device="cpu",
        ),
        progress=False,
    )
    return root, data


def test_eval_writes_the_table_json_csv_and_grid(runs):
    root, data = runs
    report = evaluate(
        str(data), [str(root / "stae")], str(root / "seg"), str(root / "results"), frames=2, device="cpu"
    )
    assert report["methods"] == ["unguarded", "median", "bilateral", "nlm", "nlm-multi", "STAE(SSIM-MSE)"]
    for method in report["methods"]:
        assert set(report["per_level"][method]) == {0, 1, 2, 3, 4}
    unguarded = report["per_level"]["unguarded"]
    assert unguarded[0]["mse"] == 0 and unguarded[4]["mse"] > unguarded[1]["mse"]
    table = (root / "results" / "table.md").read_text()
    assert "| STAE(SSIM-MSE) |" in table and "## Level 4" in table
    assert json.loads((root / "results" / "results.json").read_text())["frames_per_level"] == 2
    assert (root / "results" / "results.csv").read_text().count("\n") == 1 + 6 * 5
    # the paper's figures stand beside ours where the paper has the method
    row = next(line for line in table.splitlines() if line.startswith("| median |"))
    assert "0.5279" in row and "| unguarded |" in table and "– | – |" in table
    import cv2

    grid = cv2.imread(str(root / "results" / "grid.png"))
    # a header, five levels and the blank-region row; clean, attacked, median and STAE columns
    assert grid.shape == (20 + 6 * 2 * 128, 4 * 256, 3)
    plot = cv2.imread(str(root / "results" / "levels.png"))
    assert plot is not None and plot.shape[1] > 600 and plot.std() > 10


def test_eval_refuses_a_dataset_without_a_test_split(runs, tmp_path, capsys):
    from test_train import _synthetic

    root, _ = runs
    data = _synthetic(tmp_path / "ds", {"train": ["town01"], "val": ["town02"]})
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--runs", str(root / "stae")]
    assert main([*args, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "'test'" in err and "no episodes" in err


def test_eval_names_missing_checkpoints(runs, tmp_path, capsys):
    root, data = runs
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--out", str(tmp_path / "r")]
    assert main([*args, "--runs", str(tmp_path / "nothing")]) == 2
    assert "holds no checkpoint" in capsys.readouterr().err
    assert main([*args[:3], "--seg", str(root / "stae"), "--out", str(tmp_path / "r")]) == 2
    assert "not a segmentation model" in capsys.readouterr().err
