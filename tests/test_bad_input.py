"""Every bad input of the README's table gets a message that names it, never a traceback, and
changes nothing that was there. The table and this list are the same (a test checks it)."""

from __future__ import annotations

import json
import re
import shutil
from importlib import resources
from pathlib import Path

import pytest
import torch

from driveguard.cli import main as driveguard
from simdata.cli import main as simdata

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def base(tiny_runs, tmp_path_factory):
    """A tiny dataset, a restorer run and a segmentation run, made once."""

    root = tmp_path_factory.mktemp("bad")
    tiny_runs(root)
    return root


class _Pickled:
    def __reduce__(self):
        return (print, ("unpickled",))


def _frame(ds: Path, layer: str = "rgb") -> Path:
    return ds / "episodes" / "town01" / "ep000" / layer / "000002.png"


def _truncate(path: Path) -> None:
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])


def _edit_info(ds: Path, **changes) -> None:
    info = json.loads((ds / "info.json").read_text())
    (ds / "info.json").write_text(json.dumps({**info, **changes}))


def _train(ds: Path, out: Path) -> list[str]:
    return ["train", "--data", str(ds), "--out", str(out), "--crop", "64x32", "--max-steps", "2", "-q"]


def _eval(ds: Path, runs: Path, seg: Path, out: Path) -> list[str]:
    return [
        "eval",
        "--data",
        str(ds),
        "--runs",
        str(runs),
        "--seg",
        str(seg),
        "--out",
        str(out),
        "--frames",
        "1",
    ]


def _styles_with(tmp: Path, monkeypatch, old: str, new: str) -> None:
    """The shipped styles, with one line of suburb.toml changed, in place of the package's."""
    styles = tmp / "towns"
    styles.mkdir()
    for entry in resources.files("towns").iterdir():
        if entry.name.endswith(".toml"):
            (styles / entry.name).write_text(entry.read_text())
    text = (styles / "suburb.toml").read_text()
    assert old in text
    (styles / "suburb.toml").write_text(text.replace(old, new, 1))
    monkeypatch.setattr(
        "simdata.town.recipe.resources", type("R", (), {"files": staticmethod(lambda _: styles)})
    )


# Each case prepares its bad input in tmp (a copy of the dataset is at ds, the good runs at
# runs) and returns the commands to try, as (cli, argv).
def _truncated_png(tmp, ds, runs, mp):
    _truncate(_frame(ds))
    return [(simdata, ["check", str(ds)]), (driveguard, _train(ds, tmp / "r"))]


def _truncated_jsonl(tmp, ds, runs, mp):
    _truncate(ds / "episodes" / "town01" / "ep000" / "frames.jsonl")
    return [(simdata, ["check", str(ds)])]


def _info_wrong_type(tmp, ds, runs, mp):
    _edit_info(ds, fps="ten")
    return [(simdata, ["check", str(ds)]), (driveguard, _train(ds, tmp / "r"))]


def _newer_format(tmp, ds, runs, mp):
    _edit_info(ds, format_version=9)
    return [(simdata, ["check", str(ds)]), (driveguard, _train(ds, tmp / "r"))]


def _town_without_json(tmp, ds, runs, mp):
    (tmp / "town01").mkdir()
    return [(simdata, ["record", "--town", str(tmp / "town01"), "--out", str(tmp / "ep")])]


def _style(old: str, new: str):
    def prepare(tmp, ds, runs, mp):
        _styles_with(tmp, mp, old, new)
        return [(simdata, ["styles"])]

    return prepare


def _huge_size(tmp, ds, runs, mp):
    return [(simdata, ["generate", "--towns", "1", "--out", str(tmp / "g"), "--size", "100000x100000"])]


def _zero_fps(tmp, ds, runs, mp):
    return [(simdata, ["generate", "--towns", "1", "--out", str(tmp / "g"), "--fps", "0"])]


def _escaping_episode(tmp, ds, runs, mp):
    return [(simdata, ["view", str(ds), "--episode", "../../x"])]


def _out_is_a_file(tmp, ds, runs, mp):
    (tmp / "f").write_text("mine")
    return [
        (simdata, ["generate", "--towns", "1", "--out", str(tmp / "f")]),
        (simdata, ["view", str(ds), "--out", str(tmp / "f")]),
        (driveguard, _train(ds, tmp / "f")),
        (driveguard, _eval(ds, runs / "stae", runs / "seg", tmp / "f")),
    ]


def _other_model(tmp, ds, runs, mp):
    return [(driveguard, _eval(ds, runs / "seg", runs / "seg", tmp / "e"))]


def _unknown_filter(tmp, ds, runs, mp):
    return [
        (driveguard, [*_eval(ds, runs / "stae", runs / "seg", tmp / "e"), "--filters", "median", "wiener"])
    ]


def _truncated_checkpoint(tmp, ds, runs, mp):
    shutil.copytree(runs / "stae", tmp / "cut")
    _truncate(tmp / "cut" / "best.pt")
    return [(driveguard, _eval(ds, tmp / "cut", runs / "seg", tmp / "e"))]


def _pickled_checkpoint(tmp, ds, runs, mp):
    shutil.copytree(runs / "stae", tmp / "evil")
    ckpt = torch.load(tmp / "evil" / "best.pt", weights_only=True)
    torch.save({**ckpt, "metrics": _Pickled()}, tmp / "evil" / "best.pt")
    return [(driveguard, _eval(ds, tmp / "evil", runs / "seg", tmp / "e"))]


def _swapped_onnx(tmp, ds, runs, mp):
    from driveguard.detect import Detector
    from driveguard.restore import export, export_detector

    export_detector(Detector(), tmp / "det.onnx", {})
    export(runs / "stae", tmp / "stae.onnx")
    restore = ["restore", "--input", str(ds / "episodes" / "town01" / "ep000"), "--out", str(tmp / "o"), "-q"]
    return [
        (driveguard, [*restore, "--onnx", str(tmp / "det.onnx")]),
        (driveguard, [*restore, "--onnx", str(tmp / "stae.onnx"), "--detector", str(tmp / "stae.onnx")]),
    ]


# the README row's first cell -> (prepare, the message expected, a regular expression)
CASES = {
    "a truncated PNG in an episode": (
        _truncated_png,
        r"000002\.png(: missing or unreadable| \(missing, truncated or not a PNG\))",
    ),
    "a truncated last line of frames.jsonl": (_truncated_jsonl, r"frames\.jsonl: line \d+ is not JSON"),
    "info.json with a wrong type": (_info_wrong_type, r"info\.json: fps must be a number, got 'ten'"),
    "a dataset of a newer format version": (
        _newer_format,
        r"dataset format version 9 is not supported \(this simdata reads formats 1, 2",
    ),
    "a town folder without town.json": (
        _town_without_json,
        r"town01 is not a built town \(no town\.json\); build it with `simdata towns",
    ),
    "a style TOML with an unknown key": (
        _style("[network]\n", "[network]\ncolour = 3\n"),
        r"unknown key\(s\) \['colour'\] in towns/suburb\.toml\.network; valid keys:",
    ),
    "a style TOML with a wrong type": (
        _style("lanes = 1", 'lanes = "one"'),
        r"towns/suburb\.toml\.network\.lanes must be a number, got 'one'",
    ),
    "a style TOML with a negative density": (
        _style("vehicles_per_lane_km = ", "vehicles_per_lane_km = -"),
        r"towns/suburb\.toml\.demand: vehicles_per_lane_km must be >= 0, got -",
    ),
    "`--size 100000x100000`": (_huge_size, r"size 100000x100000 is too large; the largest is 4096x4096"),
    "`--fps 0`": (_zero_fps, r"argument --fps: must be > 0, got 0"),
    "`--episode ../../x` in view": (_escaping_episode, r"no episode '\.\./\.\./x' in .*; episodes look like"),
    "an `--out` that is a file": (_out_is_a_file, r"f is a file; give a folder to --out"),
    "a checkpoint of another model": (
        _other_model,
        r"is not a restorer checkpoint \(model .segnet.\)",
    ),
    "a classic filter that does not exist": (
        _unknown_filter,
        r"filters 'wiener': name one or more of median, bilateral, nlm, nlm-multi",
    ),
    "a truncated checkpoint": (
        _truncated_checkpoint,
        r"cut/best\.pt is not a readable checkpoint \(",
    ),
    "an attack detector's ONNX as the restorer, or a restorer's as the detector": (
        _swapped_onnx,
        r"(det\.onnx is an attack detector, not a restorer; give it as --detector"
        r"|stae\.onnx is not a DriveGuard attack detector \(model 'stae'\))",
    ),
    "a checkpoint that carries a pickled object": (
        _pickled_checkpoint,
        r"evil/best\.pt holds more than tensors and plain values .* it was not loaded",
    ),
}


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))
    }


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_named_and_changes_nothing(case, base, tmp_path, monkeypatch, capsys):
    prepare, message = CASES[case]
    ds = tmp_path / "ds"
    shutil.copytree(base / "ds", ds)
    commands = prepare(tmp_path, ds, base, monkeypatch)
    capsys.readouterr()
    before = _snapshot(tmp_path)
    for cli, argv in commands:
        try:
            code = cli(argv)
        except SystemExit as exit:  # argparse refuses an argument before anything runs
            code = exit.code
        said = capsys.readouterr()
        text = said.out + said.err  # errors go to stderr; `simdata check` lists problems on stdout
        assert code not in (0, None), (case, argv)
        assert re.search(message, text), (case, argv, text)
        assert "Traceback" not in text
        assert _snapshot(tmp_path) == before, (case, argv)  # nothing made, changed or removed


def test_the_readme_table_lists_exactly_the_tested_inputs():
    text = README.read_text()
    table = text[text.index("## Bad input") :]
    rows = [line.split("|")[1].strip() for line in table.splitlines()[1:] if line.startswith("| ")]
    assert rows[0] == "input" and rows[1:] == list(CASES)
