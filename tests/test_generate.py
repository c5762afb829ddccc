"""Generating datasets: same bytes however it runs, safe reruns, checks that find defects."""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import pty
import shutil
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from simdata.cli import main
from simdata.dataset import INFO_JSON, Dataset, EpisodeWriter, default_splits
from simdata.dataset.check import check_dataset
from simdata.dataset.generate import GenerateConfig, generate
from simdata.dataset.tasks import HOLD_ENV

TINY = GenerateConfig(
    towns=2,
    episodes_per_town=2,
    frames_per_episode=3,
    width=64,
    height=32,
    seed=0,
    dynamic_fraction=0.5,
    warmup_s=10.0,
)
TINY_ARGS = [
    "--towns",
    "2",
    "--episodes-per-town",
    "2",
    "--frames-per-episode",
    "3",
    "--size",
    "64x32",
    "--dynamic-fraction",
    "0.5",
    "--warmup-s",
    "10",
]


def _with_towns(towns_dir: Path, out: Path) -> Path:
    """Start a dataset folder with the session's towns, so generate keeps them instead of building."""
    for town in ("town01", "town02"):
        shutil.copytree(towns_dir / town, out / "towns" / town)
    return out


def _files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and "view" not in p.parts
    }


@pytest.fixture(scope="module")
def reference(towns_dir, tmp_path_factory):
    out = _with_towns(towns_dir, tmp_path_factory.mktemp("ref"))
    generate(TINY, out, workers=1)
    return out


def test_the_dataset_has_splits_totals_and_passes_check(reference):
    info = Dataset(reference).info
    assert info.complete and info.splits == {"train": ["town01"], "val": [], "test": ["town02"]}
    assert info.totals["frames"] == {"train": 6, "val": 0, "test": 6}
    assert sum(info.totals["weather"].values()) == 4 and info.totals["weather"].get("dynamic") == 2
    report = check_dataset(reference)
    assert report.ok, report.problems
    assert report.frames == {"train": 6, "test": 6}
    assert "Road" in report.class_share["train"]


def test_two_workers_give_the_same_bytes(towns_dir, reference, tmp_path):
    out = _with_towns(towns_dir, tmp_path / "ds")
    generate(TINY, out, workers=2)
    assert _files(out) == _files(reference)


def _session(sid: int) -> list[tuple[int, str]]:
    """(pid, state) of every live process of session `sid` (zombies are dead, left out)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # it ended as we looked
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append((int(stat.parent.name), fields[0]))
    return found


def _held_run(out: Path, workers: int, hold: int) -> subprocess.Popen:
    """`simdata generate` of TINY in a session of its own, each recording process stopping
    itself after `hold` frames (simdata.dataset.tasks.HOLD_ENV)."""
    cmd = [sys.executable, "-m", "simdata.cli", "generate", *TINY_ARGS, "--out", str(out)]
    return subprocess.Popen(
        [*cmd, "--workers", str(workers), "-q"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, HOLD_ENV: str(hold)},
        start_new_session=True,
    )


def _wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_a_killed_run_then_a_rerun_gives_the_same_bytes(towns_dir, reference, tmp_path):
    out = _with_towns(towns_dir, tmp_path / "ds")
    # it stops itself with one episode done and one frame of the next written
    proc = _held_run(out, workers=1, hold=TINY.frames_per_episode + 1)
    _wait_for(lambda: (proc.pid, "T") in _session(proc.pid), 120, "the run to hold")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(list((out / "episodes").glob("*/ep*/episode.json"))) == 1
    assert len(list((out / "episodes").glob("*/.*.partial-*/rgb/*.png"))) == 1  # the partial episode
    generate(TINY, out, workers=1)
    assert _files(out) == _files(reference)
    assert not list((out / "episodes").glob("*/.*"))


def test_killing_a_run_with_workers_ends_every_process_of_it(towns_dir, tmp_path):
    out = _with_towns(towns_dir, tmp_path / "ds")
    proc = _held_run(out, workers=2, hold=1)
    try:
        # both workers have recorded a frame and stopped themselves, mid-episode
        _wait_for(lambda: sum(s == "T" for _, s in _session(proc.pid)) == 2, 120, "both workers to hold")
        assert len(_session(proc.pid)) >= 3  # the run, its two workers (and multiprocessing's helpers)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        _wait_for(lambda: not _session(proc.pid), 5, "every process of the run to end")
    finally:  # leave nothing behind if it failed
        for pid, _ in _session(proc.pid):
            os.kill(pid, signal.SIGKILL)


def test_a_process_builds_a_towns_world_once_wherever_its_folder(towns_dir, tmp_path, monkeypatch):
    from collections import OrderedDict

    from simdata.dataset import tasks

    built = []
    monkeypatch.setattr(tasks, "_WORLDS", OrderedDict())
    monkeypatch.setattr(tasks, "load_world", lambda town: built.append(town.name) or town.name)
    for copy in ("a", "b"):  # as a Ray task unpacks its town: the same files in a new folder
        shutil.copytree(towns_dir / "town01", tmp_path / copy / "town01")
        assert tasks._world(str(tmp_path / copy / "town01")) == "town01"
    assert built == ["town01"]
    for town in ("town02", "town03", "town01"):  # two are kept: town01 was let go for town03
        tasks._world(str(towns_dir / town))
    assert built == ["town01", "town02", "town03", "town01"]
    (tmp_path / "a" / "town01" / "town.json").write_text("{}")  # other contents: built again
    tasks._world(str(tmp_path / "a" / "town01"))
    assert len(built) == 5


@pytest.mark.slow
def test_400_frames_are_the_same_bytes_from_run_to_run_and_with_two_workers(towns_dir, tmp_path):
    # the scale at which a pixel used to differ (the light order of pyrender's sets): 8 episodes
    # under drawn and dynamic weather, 400 frames of every layer at 256x128
    config = dataclasses.replace(TINY, episodes_per_town=4, frames_per_episode=50, width=256, height=128)
    runs = {}
    for name, workers in (("first", 1), ("second", 1), ("two workers", 2)):
        runs[name] = _with_towns(towns_dir, tmp_path / name.replace(" ", "-"))
        generate(config, runs[name], workers=workers)
    files = _files(runs["first"])
    assert sum("/rgb/" in k for k in files) == 400
    for name in ("second", "two workers"):
        again = _files(runs[name])
        assert set(files) == set(again), name
        assert not sorted(k for k in files if files[k] != again[k]), name


def test_the_ray_backend_matches_the_local_one(towns_dir, reference, tmp_path):
    pytest.importorskip("ray", reason="the Ray backend is the optional [ray] extra")
    out = _with_towns(towns_dir, tmp_path / "ds")
    generate(TINY, out, backend="ray")
    assert _files(out) == _files(reference)


def test_the_reader_round_trips_what_the_writer_wrote(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (8, 16, 3), dtype=np.uint8)
    labels = rng.integers(0, 23, (8, 16), dtype=np.uint8)
    depth = rng.uniform(0.5, 300.0, (8, 16)).astype(np.float32)
    depth[0, :3] = 0.0
    instances = rng.integers(0, 65536, (8, 16)).astype(np.uint16)
    ep = tmp_path / "ds" / "episodes" / "town01" / "ep000"
    with EpisodeWriter(ep) as writer:
        for i in range(2):
            writer.add_frame(rgb, labels, depth, {"sim_time_s": i * 0.1, "note": "x"}, instances=instances)
        writer.finish({"town": "town01", "split": "train"})
    from simdata.dataset import FORMAT_VERSION, DatasetInfo, write_info

    write_info(
        tmp_path / "ds",
        DatasetInfo(
            format_version=FORMAT_VERSION,
            generator_version="t",
            config={},
            classes=[],
            camera={"width": 16, "height": 8},
            fps=10.0,
            splits=default_splits(["town01"]),
        ),
    )
    dataset = Dataset(tmp_path / "ds")
    [episode] = dataset.episodes("train")
    frame = dataset.load_frame(episode, 1, layers=("rgb", "labels", "depth", "instances"))
    assert np.array_equal(frame["rgb"], rgb) and np.array_equal(frame["labels"], labels)
    assert frame["instances"].dtype == np.uint16 and np.array_equal(frame["instances"], instances)
    np.testing.assert_allclose(frame["depth"], depth, atol=0.005 + 1e-6)
    assert (frame["depth"][0, :3] == 0).all()
    assert [m["note"] for m in dataset.frames_meta(episode)] == ["x", "x"]
    assert list(dataset.pairs("train")) == [(episode, 0, 1)]
    with pytest.raises(IndexError, match="frame 2 is outside town01/ep000"):
        dataset.load_frame(episode, 2)


def test_a_format_v1_dataset_is_still_read_but_has_no_instances(tmp_path):
    from simdata.dataset import DatasetInfo, write_info

    ep = tmp_path / "ds" / "episodes" / "town01" / "ep000"
    with EpisodeWriter(ep) as writer:
        writer.add_frame(
            np.zeros((8, 16, 3), np.uint8),
            np.full((8, 16), 3, np.uint8),
            np.ones((8, 16)),
            {},
            instances=np.zeros((8, 16), np.uint16),
        )
        writer.finish({"town": "town01", "split": "train"})
    # what format v1 wrote: no instances/, version 1 in episode.json and info.json
    shutil.rmtree(ep / "instances")
    meta = json.loads((ep / "episode.json").read_text())
    (ep / "episode.json").write_text(json.dumps({**meta, "format_version": 1}))
    info = DatasetInfo(1, "t", {}, [], {"width": 16, "height": 8}, 10.0, default_splits(["town01"]))
    write_info(tmp_path / "ds", info)
    dataset = Dataset(tmp_path / "ds")
    [episode] = dataset.episodes()
    assert episode.format_version == 1
    assert (dataset.load_frame(episode, 0)["labels"] == 3).all()
    with pytest.raises(ValueError, match="format v1, which has no instance ids; regenerate"):
        dataset.load_frame(episode, 0, layers=("instances",))


def _copy(reference: Path, tmp_path: Path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    return out


def test_check_finds_a_deleted_frame(reference, tmp_path):
    out = _copy(reference, tmp_path)
    (out / "episodes" / "town01" / "ep001" / "labels" / "000001.png").unlink()
    report = check_dataset(out)
    assert not report.ok and any("ep001/labels/000001.png: missing" in p for p in report.problems)
    assert main(["check", str(out), "-q"]) == 1


@pytest.mark.parametrize("plant", ["unannotated", "miscounted", "unlisted"])
def test_check_verifies_instances_against_frames_jsonl(reference, tmp_path, plant):
    from simdata import classes
    from simdata.dataset import read_png

    out = _copy(reference, tmp_path)
    ep = out / "episodes" / "town02" / "ep000"
    name = "000001.png"
    labels, instances = read_png(ep / "labels" / name), read_png(ep / "instances" / name)
    assert check_dataset(out).ok
    if plant == "unannotated":  # a vehicle pixel that belongs to no actor
        labels[0, 0], instances[0, 0] = classes.ID["Vehicles"], 0
    elif plant == "unlisted":  # an actor pixel whose id frames.jsonl does not list
        labels[0, 0], instances[0, 0] = classes.ID["Vehicles"], 999
    else:  # frames.jsonl's pixel count is off by one
        lines = (ep / "frames.jsonl").read_text().splitlines()
        meta = json.loads(lines[1])
        meta["actors"] = [{"instance": 7, "id": "x", "class": "Vehicles", "pixels": 1}]
        lines[1] = json.dumps(meta)
        (ep / "frames.jsonl").write_text("\n".join(lines) + "\n")
    cv2.imwrite(str(ep / "labels" / name), labels)
    cv2.imwrite(str(ep / "instances" / name), instances)
    report = check_dataset(out)
    expected = {
        "unannotated": "1 Vehicles/Pedestrian pixel(s) with no instance id",
        "unlisted": "instance 999 (1 px) is not listed in frames.jsonl",
        "miscounted": "actor x (instance 7) lists 1 pixels, its instance has 0",
    }[plant]
    prefix = f"{ep / 'instances' / name}: {expected}"
    assert any(p.startswith(prefix) for p in report.problems), report.problems
    assert main(["check", str(out), "-q"]) == 1


def test_check_finds_a_label_outside_the_table(reference, tmp_path):
    import cv2

    out = _copy(reference, tmp_path)
    path = out / "episodes" / "town02" / "ep000" / "labels" / "000000.png"
    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    labels[0, 0] = 99
    cv2.imwrite(str(path), labels)
    report = check_dataset(out)
    assert any("000000.png: label id(s) [99] outside" in p for p in report.problems)


def _plant(out: Path, defect: str) -> tuple[Path, str]:
    """Plant one defect in a copy of the reference dataset; the file and the problem check names."""
    ep = out / "episodes" / "town02" / "ep000"
    if defect == "extra frame":
        shutil.copy(ep / "rgb" / "000000.png", ep / "rgb" / "000003.png")
        return ep / "rgb", "1 frame(s) beyond n_frames=3, e.g. 000003.png"
    if defect == "wrong size":
        path = ep / "rgb" / "000001.png"
        cv2.imwrite(str(path), np.zeros((16, 64, 3), np.uint8))
        return path, "shape (16, 64, 3), expected (32, 64, 3)"
    if defect == "index gap":
        lines = (ep / "frames.jsonl").read_text().splitlines()
        meta = json.loads(lines[2])
        lines[2] = json.dumps({**meta, "index": 3})
        (ep / "frames.jsonl").write_text("\n".join(lines) + "\n")
        return ep / "frames.jsonl", "line 3 is frame 3, expected 2 (a gap or a repeat)"
    if defect == "two splits":
        info = json.loads((out / "info.json").read_text())
        info["splits"]["val"] = ["town02"]
        (out / "info.json").write_text(json.dumps(info))
        return out / "info.json", "town town02 is in two splits: test and val"
    assert defect == "frame count"
    meta = json.loads((ep / "episode.json").read_text())
    (ep / "episode.json").write_text(json.dumps({**meta, "n_frames": 4}))
    return ep / "frames.jsonl", "3 lines for 4 frames"


@pytest.mark.parametrize("defect", ["extra frame", "wrong size", "index gap", "two splits", "frame count"])
def test_check_finds_each_planted_defect(reference, tmp_path, defect):
    out = _copy(reference, tmp_path)
    path, problem = _plant(out, defect)
    problems = check_dataset(out).problems
    assert any(p.startswith(f"{path}: {problem}") for p in problems), problems
    assert main(["check", str(out), "-q"]) == 1


def test_check_finds_a_crack_in_the_ground(reference, tmp_path):
    from simdata import classes

    out = _copy(reference, tmp_path)
    path = out / "episodes" / "town02" / "ep000" / "labels" / "000000.png"
    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert labels[-1, 5] == classes.ID["Road"]  # the bottom row is road, in front of the ego
    labels[-1, 5] = classes.ID["Sky"]
    cv2.imwrite(str(path), labels)
    problems = check_dataset(out).problems
    assert f"{path}: 1 Sky pixel(s) below the ground (a crack in the world)" in problems
    assert f"{path}: Sky and depth 0 disagree" in problems


def test_check_finds_a_town_in_two_splits(reference, tmp_path):
    out = _copy(reference, tmp_path)
    info = json.loads((out / INFO_JSON).read_text())
    info["splits"]["val"] = ["town01"]
    (out / INFO_JSON).write_text(json.dumps(info))
    report = check_dataset(out)
    assert any("town town01 is in two splits" in p for p in report.problems)


def test_a_different_config_is_refused_and_nothing_is_touched(reference, tmp_path, capsys):
    out = _copy(reference, tmp_path)
    before = _files(out)
    args = [a if a != "3" else "4" for a in TINY_ARGS]  # 4 frames per episode instead of 3
    assert main(["generate", *args, "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "holds a different dataset" in err and "frames_per_episode" in err and "--overwrite" in err
    assert _files(out) == before


def test_an_unknown_format_version_is_named(reference, tmp_path, capsys):
    out = _copy(reference, tmp_path)
    info = json.loads((out / INFO_JSON).read_text())
    info["format_version"] = 7
    (out / INFO_JSON).write_text(json.dumps(info))
    assert main(["generate", *TINY_ARGS, "--out", str(out), "-q"]) == 2
    assert "format version 7 is not supported" in capsys.readouterr().err
    assert main(["check", str(out), "-q"]) == 1


def test_a_folder_that_is_not_a_dataset_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["generate", *TINY_ARGS, "--out", str(tmp_path), "-q"]) == 2
    assert "is not empty and is not a dataset" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--towns", "0"], "--towns: must be >= 1, got 0"),
        (["--towns", "abc"], "--towns: must be a whole number >= 1, got 'abc'"),
        (["--towns", "2", "--frames-per-episode", "-3"], "--frames-per-episode: must be >= 1, got -3"),
        (["--towns", "2", "--size", "big"], "size must be WxH"),
    ],
)
def test_bad_generate_arguments_are_named(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["generate", *args, "--out", str(tmp_path / "ds")])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_view_writes_a_page_with_an_h264_video_per_episode(reference, tmp_path):
    import av

    from simdata.dataset.view import view

    out = _copy(reference, tmp_path)
    written = view(out)
    page = written["page"].read_text()
    assert "town01" in page and "town02" in page and page.count("<svg") == 4 and "data:image/png" in page
    assert "<p>classes of train (" in page and "<p>frames with a vehicle within 50 m: " in page
    videos = {k: p for k, p in written.items() if k != "page"}
    assert sorted(videos) == [e.key for e in Dataset(out).episodes()]  # every episode, not one per town
    for path in videos.values():
        assert f"<video src='{path.name}'" in page
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
            frames = list(container.decode(stream))
        assert len(frames) == 3 and (frames[0].width, frames[0].height) == (
            3 * 64,
            32,
        )  # RGB | labels | depth


def _check_stderr(dataset: Path, *, terminal: bool) -> str:
    """`simdata check`'s stderr, written to a pipe or to a pseudo-terminal."""
    command = [sys.executable, "-m", "simdata.cli", "check", str(dataset)]
    if not terminal:
        return subprocess.run(command, capture_output=True, text=True, check=True).stderr
    primary, secondary = pty.openpty()
    fcntl.ioctl(secondary, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=secondary)
    os.close(secondary)
    chunks = []
    while True:
        try:
            chunk = os.read(primary, 4096)
        except OSError:  # the terminal closes when the command ends
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(primary)
    assert proc.wait() == 0
    return b"".join(chunks).decode(errors="replace")


def test_progress_bars_show_on_a_terminal_only(reference):
    assert "episodes" in _check_stderr(reference, terminal=True)
    assert "episodes" not in _check_stderr(reference, terminal=False)


def _rrd_chunks(path: Path) -> dict[str, list]:
    """Rerun's own reader: the record batches of each entity in a .rrd file."""
    from rerun.chunk import RrdReader

    chunks: dict[str, list] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        chunks.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return chunks


def test_a_rerun_recording_holds_every_frame_of_every_layer(reference, tmp_path):
    out = tmp_path / "all.rrd"
    assert main(["view", str(reference), "--rerun", "--out", str(out)]) == 0
    chunks = _rrd_chunks(out)
    episodes = Dataset(reference).episodes()
    for ep in episodes:
        frames = Dataset.frames_meta(ep)
        for entity in ("camera/rgb", "camera/labels", "camera/depth", "camera/instances", "actors"):
            batches = chunks[f"/{ep.key}/world/{entity}"]
            indices = sorted(i for b in batches for i in b.column("frame").to_pylist())
            assert indices == list(range(ep.n_frames)), (ep.key, entity)
        for entity in ("roads", "sidewalks", "ego_path"):
            assert f"/{ep.key}/world/{entity}" in chunks
        assert sum(b.num_rows for b in chunks[f"/{ep.key}/weather/fog_density"]) == ep.n_frames
        # the boxes of frame 0 are the actors frames.jsonl lists, with their CARLA class ids
        (first,) = [b for b in chunks[f"/{ep.key}/world/actors"] if 0 in b.column("frame").to_pylist()]
        row = first.column("frame").to_pylist().index(0)
        labels = first.column("Boxes3D:labels")[row].as_py() or []
        assert labels == [a["id"] for a in frames[0]["actors"]]
        # the camera: a static pinhole with K, and a pose per frame
        (pinhole,) = [
            b for b in chunks[f"/{ep.key}/world/camera"] if "Pinhole:image_from_camera" in b.schema.names
        ]
        k = np.asarray(pinhole.column("Pinhole:image_from_camera")[0].as_py()).reshape(3, 3).T
        assert np.allclose(k, Dataset(reference).info.camera["K"])
    (context,) = chunks["/"]
    assert "Pedestrian" in str(context.column("AnnotationContext:context")[0])


def test_a_rerun_recording_of_one_episode_and_bad_names(reference, tmp_path, capsys):
    assert (
        main(
            ["view", str(reference), "--rerun", "--episode", "town01/ep001", "--out", str(tmp_path / "a.rrd")]
        )
        == 0
    )
    assert {
        p.split("/")[1] + "/" + p.split("/")[2] for p in _rrd_chunks(tmp_path / "a.rrd") if p.count("/") > 2
    } == {"town01/ep001"}
    assert main(["view", str(reference), "--rerun", "--out", str(tmp_path / "a.mp4")]) == 2
    assert "a Rerun recording is a .rrd file" in capsys.readouterr().err
    assert (
        main(
            ["view", str(reference), "--rerun", "--episode", "town09/ep000", "--out", str(tmp_path / "b.rrd")]
        )
        == 2
    )
    assert "no episode 'town09/ep000'" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.rrd"]  # nothing half-written


def test_the_cityscapes_export_has_its_layout_names_and_label_table(reference, tmp_path):
    from cityscapesscripts.helpers.csHelpers import getCsFileInfo
    from cityscapesscripts.helpers.labels import id2label

    from simdata.dataset.export import CITYSCAPES_LABELS, export

    out = tmp_path / "cs"
    assert main(["export", str(reference), "--out", str(out)]) == 0
    for label_id, (name, rgb, instances) in CITYSCAPES_LABELS.items():  # the official table
        official = id2label[label_id]
        assert (official.name, official.color, official.hasInstances) == (name, rgb, instances)
    for ep in Dataset(reference).episodes():
        meta = Dataset.frames_meta(ep)
        for index in range(ep.n_frames):
            stem = f"{ep.town}_{int(ep.name[2:]):06d}_{index:06d}"
            rgb = out / "leftImg8bit" / ep.split / ep.town / f"{stem}_leftImg8bit.png"
            info = getCsFileInfo(str(rgb))
            assert (info.city, int(info.sequenceNb), int(info.frameNb), info.type) == (
                ep.town,
                int(ep.name[2:]),
                index,
                "leftImg8bit",
            )
            assert rgb.read_bytes() == (ep.path / "rgb" / f"{index:06d}.png").read_bytes()
            assert (out / "leftImg8bit_sequence" / ep.split / ep.town / rgb.name).is_file()
            gt = out / "gtFine" / ep.split / ep.town
            ids = cv2.imread(str(gt / f"{stem}_gtFine_labelIds.png"), cv2.IMREAD_UNCHANGED)
            inst = cv2.imread(str(gt / f"{stem}_gtFine_instanceIds.png"), cv2.IMREAD_UNCHANGED)
            colour = cv2.imread(str(gt / f"{stem}_gtFine_color.png"))[:, :, ::-1]
            labels = Dataset.load_frame(ep, index, ("labels", "instances"))
            assert np.array_equal(ids == 7, np.isin(labels["labels"], [6, 7]))  # Road and RoadLine are road
            assert np.array_equal(ids == 23, labels["labels"] == 13)  # Sky
            for c in np.unique(ids):
                assert (colour[ids == c] == CITYSCAPES_LABELS[int(c)][1]).all()
            things = inst >= 1000
            assert np.array_equal(inst[things] // 1000, ids[things]) and np.array_equal(
                inst[~things], ids[~things]
            )
            for actor in meta[index]["actors"]:  # each actor's pixels take its type's label
                pixels = labels["instances"] == actor["instance"]
                expected = {"bus": 28, "truck": 27, "bicycle": 33, "motorcycle": 32, "pedestrian": 24}.get(
                    actor["type"], 26
                )
                assert (ids[pixels] == expected).all() and len(np.unique(inst[pixels])) <= 1
    assert json.loads((out / "simdata.json").read_text())["frames"] == {"train": 6, "test": 6}
    with pytest.raises(FileExistsError, match="already exists"):
        export(reference, out)


def test_the_official_cityscapes_evaluation_reads_the_export(reference, tmp_path):
    from cityscapesscripts.evaluation import evalPixelLevelSemanticLabeling as official

    from simdata.dataset.export import export

    export(reference, tmp_path / "cs")
    truth = sorted(str(p) for p in (tmp_path / "cs" / "gtFine").glob("*/*/*_gtFine_labelIds.png"))
    official.args.quiet, official.args.JSONOutput = True, False
    official.args.evalInstLevelScore = False  # its instance path calls np.in1d, gone in numpy 2.4
    assert official.evaluateImgLists(truth, truth, official.args)["averageScoreClasses"] == 1.0
    # a prediction that calls every car road: the evaluation sees it
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    predicted = []
    for path in truth:
        ids = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        ids[ids == 26] = 7
        predicted.append(str(wrong / Path(path).name))
        cv2.imwrite(predicted[-1], ids)
    scores = official.evaluateImgLists(predicted, truth, official.args)["classScores"]
    assert scores["car"] == 0.0 and 0 < scores["road"] < 1.0 and scores["sky"] == 1.0


def test_a_failing_export_leaves_nothing(reference, tmp_path, monkeypatch):
    from simdata.dataset import export as export_module

    calls = [0]
    real = export_module.write_png

    def fail_later(path, image):
        calls[0] += 1
        if calls[0] > 5:
            raise OSError("disk full")
        real(path, image)

    monkeypatch.setattr(export_module, "write_png", fail_later)
    with pytest.raises(OSError, match="disk full"):
        export_module.export(reference, tmp_path / "cs")
    assert list(tmp_path.iterdir()) == []
