"""The command lines: bad input gets a clear error, good input builds towns, every flag is described."""

from __future__ import annotations

import argparse
import dataclasses
import importlib

import pytest

from driveguard.cli import build_parser as driveguard_parser
from driveguard.config import DetectConfig, SegConfig, TrainConfig
from simdata import __version__
from simdata.cli import build_parser as simdata_parser
from simdata.cli import main
from simdata.dataset.config import GenerateConfig, RecordConfig


@pytest.mark.parametrize(
    "value, message",
    [
        ("0", "--towns: must be >= 1, got 0"),
        ("-2", "--towns: must be >= 1, got -2"),
        ("five", "--towns: must be a whole number >= 1, got 'five'"),
    ],
)
def test_bad_town_counts_are_named(tmp_path, capsys, value, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["towns", "--towns", value, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unknown_style_is_named_with_the_valid_ones(tmp_path, capsys):
    assert main(["towns", "--towns", "1", "--style", "metropolis", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown town style 'metropolis'" in err and "downtown" in err


def test_unwritable_output_folder_is_named(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["towns", "--towns", "1", "--out", str(blocker / "towns"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "cannot write to output folder" in err and "--out" in err


def test_missing_import_file_is_named(tmp_path, capsys):
    missing = tmp_path / "city.osm"
    assert main(["towns", "--import", str(missing), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert f"import file {missing} does not exist" in capsys.readouterr().err


def test_no_count_and_no_import_says_what_to_give(tmp_path, capsys):
    assert main(["towns", "--out", str(tmp_path)]) == 2
    assert "--towns N" in capsys.readouterr().err


def test_builds_towns_and_prints_their_numbers(tmp_path, capsys):
    out = tmp_path / "towns"
    assert main(["towns", "--towns", "1", "--style", "oldtown", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "town01   oldtown" in printed and "1 built" in printed
    assert (out / "town01" / "town.json").is_file()
    assert main(["towns", "--towns", "1", "--style", "oldtown", "--out", str(out)]) == 0
    assert "0 built, 1 already complete" in capsys.readouterr().out


def test_styles_lists_the_registry(capsys):
    assert main(["styles"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["town01", "downtown", "grid"] and len(lines) >= 7
    # highway-env scenes get no town number: town06 is downtown again, with a new seed
    assert lines[5].split()[:3] == ["--style", "motorway", "highway"]


def _commands():
    for program, build in (("simdata", simdata_parser), ("driveguard", driveguard_parser)):
        parser = build()
        (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        for name, command in sub.choices.items():
            yield f"{program} {name}", command


@pytest.mark.parametrize("name, command", list(_commands()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_flag_has_a_help_line_that_shows_its_default(name, command):
    text = command.format_help()
    for action in command._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{name} {action.option_strings or action.dest} has no help line"
        default = action.default
        if action.option_strings and default not in (None, False, []):
            shown = str(default)
            if isinstance(default, tuple) and isinstance(action.nargs, int):  # typed one by one
                shown = " ".join(map(str, default))  # as --channels 24 48 96 192
            elif isinstance(default, tuple):  # a WxH size of ints, or a LO,HI range such as --saturation
                shown = ("x" if all(isinstance(v, int) for v in default) else ",").join(map(str, default))
            line = " ".join(text.split())  # argparse wraps help text
            assert "default" in action.help or f"(default: {shown})" in line, (name, action.option_strings)


# fields with no flag of their own: the frame size is --size; styles is --style (repeatable);
# the camera mount and the dynamic weather's start are set by `simdata generate` per episode
FLAGLESS = {"width", "height", "styles", "mount_height_m", "weather_start"}


@pytest.mark.parametrize(
    ("program", "command", "config"),
    [
        ("driveguard", "train", TrainConfig),
        ("driveguard", "train-seg", SegConfig),
        ("driveguard", "train-detect", DetectConfig),
        ("simdata", "record", RecordConfig),
        ("simdata", "generate", GenerateConfig),
    ],
)
def test_every_config_field_has_a_flag_whose_default_is_the_configs(program, command, config):
    parser = dict(_commands())[f"{program} {command}"]
    flags = {a.dest: a for a in parser._actions}
    for field in dataclasses.fields(config):
        if field.name in FLAGLESS:
            continue
        assert field.name in flags, f"{program} {command} has no --{field.name.replace('_', '-')}"
        if field.default is not dataclasses.MISSING:
            assert flags[field.name].default == field.default, field.name
        else:
            assert flags[field.name].required, field.name
    if "width" in {f.name for f in dataclasses.fields(config)}:
        assert flags["size"].default == (config.width, config.height)


@pytest.mark.parametrize("program", ["simdata", "driveguard"])
def test_version_is_printed(program, capsys):
    with pytest.raises(SystemExit) as exit_info:
        importlib.import_module(f"{program}.cli").main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"{program} {__version__}"
