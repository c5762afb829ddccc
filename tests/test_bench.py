"""`simdata bench`: the crowd it reports, and loops run side by side as `simdata generate` runs them."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from simdata.bench import _crowd, format_report, run_bench
from simdata.snapshot import PersonState


def test_crowd_counts_actors_within_150_m_of_the_camera_but_not_the_ego(car, snap):
    ego = car(0.0, 0.0, 0.0, vid="ego")
    vehicles = [
        ego,
        car(100.0, 0.0, 0.0, vid="near"),
        car(0.0, -149.0, 0.0, vid="edge"),
        car(160.0, 0.0, 0.0),
    ]
    persons = [
        PersonState(id=f"p{i}", position=(x, 5.0), yaw_rad=0.0, speed_mps=1.0)
        for i, x in enumerate((10, 200))
    ]
    s = replace(snap(vehicles, persons), ego=ego)
    assert _crowd(s, (0.0, 0.0)) == (2, 1)
    assert _crowd(s, (150.0, 0.0)) == (2, 2)  # seen from there: "near" and the far car, both people


def test_two_loops_at_once_report_what_they_make_together(towns_dir):
    result = run_bench(size=(64, 32), frames=3, town_dir=towns_dir / "town05", warmup_frames=1, workers=2)
    assert result["workers"] == 2 and result["town"]
    # the machine's rate: both loops' rates summed, above either loop's own
    assert result["fps_all_sim_render"] > 1.5 * result["fps_sim_render"] > 0
    assert result["fps_all_wall"] > 0
    assert result["world_build_s"] > 0  # each loop built the town's world before its frames
    report = format_report(result)
    assert "2 loops at once" in report and "all loops" in report and "world build" in report
    assert json.loads(report.splitlines()[-1]) == result


def test_bad_worker_count_is_named():
    with pytest.raises(ValueError, match="workers must be >= 1, got 0"):
        run_bench(workers=0)
