"""Evaluation: every method at every level, in the paper's table layout, from checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest

from driveguard.cli import main
from driveguard.evaluate import TILE, _header, evaluate
from driveguard.segment import SegConfig, train_seg
from driveguard.train import TrainConfig, train


@pytest.fixture(scope="module")
def runs(synthetic_dataset, tmp_path_factory):

    root = tmp_path_factory.mktemp("eval")
    data = synthetic_dataset(root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]})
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
    # filters are named with their parameters; an unchanged frame's PSNR is shown as infinite
    row = next(line for line in table.splitlines() if line.startswith("| median (ksize="))
    level0 = table[table.index("## Level 0") :]
    assert "| unguarded | 0.0000 | ∞ | 1.0000 | 1.00 |" in level0
    assert unguarded[0]["colour"] == 1.0 and "colour" in report["mean_levels_1_4"]["STAE(SSIM-MSE)"]
    # per-class IoU: the classes of the test frames, whose mean is the mIoU; the road users' table
    for method in report["methods"]:
        iou = report["per_level"][method][0]["class_iou"]
        assert iou and all(0 <= v <= 1 for v in iou.values())
        assert report["per_level"][method][0]["miou"] == pytest.approx(sum(iou.values()) / len(iou))
    assert set(report["per_level"]["median"][3]["class_iou"]) == set(unguarded[0]["class_iou"])
    assert "## IoU of Vehicles and Pedestrian" in table
    assert "0.5279" in row and "| unguarded |" in table and "– | – |" in table
    import cv2

    grid = cv2.imread(str(root / "results" / "grid.png"))
    # a header, five levels and the blank-region row; clean, attacked, median and STAE columns
    assert grid.shape == (20 + 6 * 2 * 128, 4 * 256, 3)
    # finding 3's verdict is the one the numbers give (lower MSE, higher everything else)
    from driveguard.evaluate import METRICS

    mean = report["mean_levels_1_4"]
    best = all(
        (mean["STAE(SSIM-MSE)"][k] < mean[m][k]) if k == "mse" else (mean["STAE(SSIM-MSE)"][k] > mean[m][k])
        for m in report["methods"]
        if m != "STAE(SSIM-MSE)"
        for k in METRICS
    )
    text = (root / "results" / "findings.md").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("3."))
    assert ("**holds**" if best else "**does not hold**") in line
    plot = cv2.imread(str(root / "results" / "levels.png"))
    assert plot is not None and plot.shape[1] > 600 and plot.std() > 10


def test_eval_refuses_a_dataset_without_a_test_split(synthetic_dataset, runs, tmp_path, capsys):

    root, _ = runs
    data = synthetic_dataset(tmp_path / "ds", {"train": ["town01"], "val": ["town02"]})
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--runs", str(root / "stae")]
    assert main([*args, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "'test'" in err and "no episodes" in err


def test_two_runs_of_one_configuration_are_told_apart(runs, tmp_path):
    import shutil

    root, data = runs
    shutil.copytree(root / "stae", tmp_path / "stae-long")
    report = evaluate(
        str(data),
        [str(root / "stae"), str(tmp_path / "stae-long")],
        str(root / "seg"),
        str(tmp_path / "r"),
        frames=1,
        device="cpu",
    )
    assert report["methods"][-2:] == ["STAE(SSIM-MSE) [stae]", "STAE(SSIM-MSE) [stae-long]"]


def test_clean_chroma_rows_score_the_output_with_the_clean_colour(runs, tmp_path):
    root, data = runs
    out = tmp_path / "r"
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--runs", str(root / "stae")]
    assert main([*args, "--out", str(out), "--frames", "1", "--device", "cpu", "-q", "--clean-chroma"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["methods"][-2:] == ["STAE(SSIM-MSE)", "STAE(SSIM-MSE) + clean chroma"]
    for level in ("1", "4"):
        plain, oracle = (report["per_level"][m][level] for m in report["methods"][-2:])
        # the clean frame's colour exactly, the restorer's brightness: not the plain row
        assert oracle["colour"] == pytest.approx(1.0, abs=0.02) and oracle["mse"] != plain["mse"]
    table = (out / "table.md").read_text()
    assert "| STAE(SSIM-MSE) + clean chroma |" in table and "an upper bound, not a method" in table
    # an upper bound is no rival: finding 3 judges STAE against the other methods only
    finding = next(ln for ln in (out / "findings.md").read_text().splitlines() if ln.startswith("3."))
    assert "clean chroma" not in finding


def test_eval_compares_only_the_filters_named(runs, tmp_path, capsys):
    root, data = runs
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--runs", str(root / "stae")]
    out = tmp_path / "r"
    assert (
        main([*args, "--out", str(out), "--frames", "1", "--device", "cpu", "-q", "--filters", "bilateral"])
        == 0
    )
    report = json.loads((out / "results.json").read_text())
    assert report["methods"] == ["unguarded", "bilateral", "STAE(SSIM-MSE)"]
    assert list(report["filters"]) == ["bilateral"] and "| median" not in (out / "table.md").read_text()
    # the grid's filter column is the first filter named: the grid is still drawn
    assert (out / "grid.png").is_file()
    # a filter that does not exist: named, with the ones that do, and nothing written
    assert main([*args, "--out", str(tmp_path / "bad"), "--filters", "median", "wiener"]) == 2
    err = capsys.readouterr().err
    assert "'wiener'" in err and "nlm-multi" in err and not (tmp_path / "bad").exists()


def test_eval_names_missing_checkpoints(runs, tmp_path, capsys):
    root, data = runs
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--out", str(tmp_path / "r")]
    assert main([*args, "--runs", str(tmp_path / "nothing")]) == 2
    assert "holds no checkpoint" in capsys.readouterr().err
    assert main([*args[:3], "--seg", str(root / "stae"), "--out", str(tmp_path / "r")]) == 2
    assert "not a segmentation model" in capsys.readouterr().err


def test_findings_check_the_papers_claims_against_the_numbers():
    from driveguard.evaluate import LEVELS, METRICS, findings

    def row(q: float) -> dict:
        # one quality knob q: higher is better on every metric (MSE falls)
        return {"mse": 0.1 / q, "psnr": 10 * q, "ssim": 0.1 * q, "pixel_accuracy": 0.1 * q, "miou": 0.05 * q}

    quality = {
        "unguarded": 1,
        "median": 2,
        "AE(MSE)": 3,
        "SCAE(MSE)": 4,
        "SCAE(SSIM)": 5,
        "SCAE(SSIM-MSE)": 6,
    }
    quality["STAE(SSIM-MSE)"] = 7
    per_level = {m: {lv: row(q) for lv in LEVELS} for m, q in quality.items()}
    per_level["unguarded"][0] = row(7.2)  # clean frames
    mean = {m: {k: per_level[m][1][k] for k in METRICS} for m in quality}
    text = findings({"methods": list(quality), "per_level": per_level, "mean_levels_1_4": mean})
    lines = text.splitlines()
    assert "**holds**; SCAE is better on 5 of 5" in lines[2]
    assert "**holds**" in lines[3] and "**holds**" in lines[4] and "best on all" in lines[4]
    assert "97.2% of clean pixel accuracy" in lines[5] and "**holds**" in lines[5]
    # make the median filter win on mIoU: STAE is then not best on every metric
    mean["median"]["miou"] = 1.0
    assert "miou: behind median" in findings(
        {"methods": list(quality), "per_level": per_level, "mean_levels_1_4": mean}
    )
    # make train's STAE, its loss with a term added, is judged as the paper's STAE
    named = "STAE(SSIM-MSE + 2 chroma-MSE)"
    for table in (per_level, mean):
        table[named] = table.pop("STAE(SSIM-MSE)")
    methods = [named if m == "STAE(SSIM-MSE)" else m for m in quality]
    lines = findings({"methods": methods, "per_level": per_level, "mean_levels_1_4": mean}).splitlines()
    assert lines[4].startswith(f"3. {named} is best") and "miou: behind median" in lines[4]
    assert f"{named} reaches 97.2% of clean pixel accuracy" in lines[5]


def test_eval_attacks_with_the_profile_the_restorers_were_trained_under(runs, tmp_path, capsys):
    root, data = runs
    report = json.loads((root / "results" / "results.json").read_text())
    assert report["attacks"] == "paper" and report["attack_profile"]["strength"] == "upto"
    assert "Attack profile `paper`" in (root / "results" / "table.md").read_text()
    args = ["eval", "--data", str(data), "--seg", str(root / "seg"), "--runs", str(root / "stae")]
    assert main([*args, "--out", str(tmp_path / "r"), "--attacks", "strong"]) == 2
    err = capsys.readouterr().err
    assert (
        "--attacks strong differs from the profile" in err and "(paper)" in err and "--cross-profile" in err
    )
    strong = evaluate(
        str(data),
        [str(root / "stae")],
        str(root / "seg"),
        str(tmp_path / "r"),
        frames=1,
        device="cpu",
        attacks="strong",
        cross_profile=True,
    )
    assert strong["attacks"] == "strong"
    assert strong["per_level"]["unguarded"][4]["psnr"] < report["per_level"]["unguarded"]["4"]["psnr"]


def test_restorers_of_two_profiles_are_not_mixed_silently():
    from driveguard.evaluate import choose_profile

    assert choose_profile(["a", "b"], ["strong", "strong"], None, False) == "strong"
    assert choose_profile([], [], None, False) == "paper"
    with pytest.raises(ValueError, match=r"different attack profiles: a \(paper\), b \(strong\)"):
        choose_profile(["a", "b"], ["paper", "strong"], None, False)
    assert choose_profile(["a", "b"], ["paper", "strong"], "strong", True) == "strong"
    with pytest.raises(ValueError, match="unknown attack profile 'mild'"):
        choose_profile(["a"], ["paper"], "mild", False)


def test_a_tiny_end_to_end_run_twice_gives_the_same_results_json(synthetic_dataset, tmp_path):

    outputs = []
    for attempt in ("a", "b"):
        root = tmp_path / attempt
        data = synthetic_dataset(root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]})
        common = dict(data=str(data), batch_size=2, crop=(64, 32), device="cpu")
        train(
            TrainConfig(out=str(root / "stae"), model="stae", max_steps=3, val_frames=1, **common),
            progress=False,
        )
        train_seg(SegConfig(out=str(root / "seg"), max_steps=5, val_frames=2, **common), progress=False)
        evaluate(
            str(data), [str(root / "stae")], str(root / "seg"), str(root / "results"), frames=2, device="cpu"
        )
        outputs.append((root / "results" / "results.json").read_bytes())
    assert outputs[0] == outputs[1]


def test_a_level_with_some_unchanged_frames_shows_the_mean_over_the_others():
    from driveguard.evaluate import _psnr

    # a gated row at level 0: 37 of 40 frames not flagged (unchanged), 3 restored at about 31 dB
    mixed = {"mse": 0.0001, "psnr": (37 * 100 + 3 * 31.0) / 40, "unchanged_frames": 37, "frames": 40}
    assert _psnr({**mixed, "psnr_changed": 31.0}) == "31.00 (37 of 40 frames unchanged: ∞)"
    assert (
        _psnr({"mse": 0.0, "psnr": 100.0, "unchanged_frames": 40, "frames": 40, "psnr_changed": None}) == "∞"
    )
    assert (
        _psnr({"mse": 0.002, "psnr": 27.0, "unchanged_frames": 0, "frames": 40, "psnr_changed": 27.0})
        == "27.00"
    )


def test_a_long_column_name_in_the_grid_stays_above_its_own_column():
    long = "STAE(SSIM-MSE + 2 chroma-MSE) [stae-fin22]"
    strip = _header([long, long])
    # the first name reaches past the middle of its column but not into the next one
    inked = np.flatnonzero((strip < 128).any(axis=(0, 2)))
    assert inked.min() < TILE[0] // 2 and TILE[0] - 24 <= inked[inked < TILE[0] + 4].max() < TILE[0] - 2
    assert (strip[:, TILE[0] : TILE[0] + 4] == 255).all()
