"""The attack calibration and the training benchmark, on the tiny synthetic dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from driveguard.calibrate import TARGET, distance, filter_scores, format_table
from driveguard.cli import main
from driveguard.data import RestorationFrames
from driveguard.degrade import PROFILES
from simdata.dataset import Dataset


@pytest.fixture(scope="module")
def data(synthetic_dataset, tmp_path_factory):

    return synthetic_dataset(
        tmp_path_factory.mktemp("cal"), {"train": ["town01"], "val": ["town02"], "test": ["town03"]}
    )


def test_distance_is_zero_at_the_papers_rows_and_grows_away_from_them():
    assert distance(TARGET) == 0
    off = {f: dict(v) for f, v in TARGET.items()}
    off["median"]["psnr"] += 2.8
    assert distance(off) == pytest.approx(2.8 / TARGET["median"]["psnr"])


def test_filter_scores_rank_strong_further_from_the_paper_than_paper(data):
    scores = {name: filter_scores(str(data), prof, frames=3) for name, prof in PROFILES.items()}
    for s in scores.values():
        assert set(s["per_level"]) == {0, 1, 2, 3, 4} and set(s["distance"]) == {"levels 1-4", "levels 0-4"}
        level = s["per_level"]
        assert level[1]["attacked"]["psnr"] > level[4]["attacked"]["psnr"]
    paper, strong = scores["paper"]["averages"], scores["strong"]["averages"]
    assert paper["levels 1-4"]["median"]["psnr"] > strong["levels 1-4"]["median"]["psnr"]
    table = format_table(list(scores.values()))
    assert table.splitlines()[2].startswith("| | the paper | 28.16 | 0.748 | 25.35 | 0.488")
    assert "| 1 | paper |" in table and "| 2 | strong |" in table


def test_bench_train_times_every_setup_and_needs_data(data, capsys):
    assert main(["bench", "--train", "--steps", "1", "--repeats", "1"]) == 2
    assert "--train needs --data DIR" in capsys.readouterr().err
    from driveguard.bench import format_train_report, train_bench

    result = train_bench(
        str(data), crop=(64, 32), batch_size=2, steps=2, repeats=1, setups=((0, "fp32", None), (0, "fp32", 1))
    )
    assert result["images_per_s"]["workers=0 fp32"] > 0 and result["speedup"]["workers=0 fp32"] == 1.0
    assert result["images_per_s"]["workers=0 fp32 1 thread"] > 0  # samples made one by one, to compare
    # on glibc the benchmark trains as the command line does, with freed memory kept
    assert result["malloc"] == "keep" and "malloc: keep" in format_train_report(result).splitlines()[0]
    assert json.loads(json.dumps(result))["crop"] == "64x32"


def test_the_frame_cache_gives_the_frames_the_files_hold(data):
    cached = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True, cache=True)
    plain = RestorationFrames(data, "train", temporal=True, crop=(64, 32), augment=True)
    for i in (0, 3, 0):
        a, b = cached[i], plain[i]
        assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    # items 0 and 3 are frames 1 and 4 with their previous frames 0 and 3, each decoded once
    assert sorted(i for _, i in cached.cache.frames) == [0, 1, 3, 4] and not plain.cache.frames


def test_load_frame_reads_only_the_layers_asked_for(data):
    ds = Dataset(data)
    episode = ds.episodes("train")[0]
    assert set(ds.load_frame(episode, 1, ("rgb",))) == {"rgb"}
    assert np.array_equal(
        ds.load_frame(episode, 1, ("labels",))["labels"], ds.load_frame(episode, 1)["labels"]
    )
    with pytest.raises(ValueError, match=r"unknown layers \['normals'\]"):
        ds.load_frame(episode, 1, ("rgb", "normals"))
