"""Building towns: every style, determinism, reruns, imports and failures."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from simdata.town import sumo
from simdata.town.build import (
    NET_FILE,
    ROUTE_FILE,
    build_town,
    build_towns,
    plan_towns,
)
from simdata.town.info import TOWN_JSON, read_town
from simdata.town.network import read_network
from simdata.town.recipe import STYLE_ORDER

SUMO_GAME = sumo.sumo_home() / "tools" / "game"

TINY_OSM = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6">
  <bounds minlat="52.0000" minlon="13.0000" maxlat="52.0040" maxlon="13.0060"/>
  {nodes}
  {ways}
</osm>
"""


def _tiny_osm(path: Path) -> Path:
    """A 3x3 block of residential streets, about 400 x 440 m."""
    nodes, ways = [], []
    for i in range(3):
        for j in range(3):
            nodes.append(
                f'<node id="{1 + 3 * i + j}" lat="{52.0 + 0.002 * i:.4f}" lon="{13.0 + 0.003 * j:.4f}"/>'
            )
    tags = '<tag k="highway" v="residential"/><tag k="maxspeed" v="30"/>'
    way = 100
    for i in range(3):
        refs = "".join(f'<nd ref="{1 + 3 * i + j}"/>' for j in range(3))
        ways.append(f'<way id="{way}">{refs}{tags}</way>')
        way += 1
        refs = "".join(f'<nd ref="{1 + 3 * j + i}"/>' for j in range(3))
        ways.append(f'<way id="{way}">{refs}{tags}</way>')
        way += 1
    path.write_text(TINY_OSM.format(nodes="\n  ".join(nodes), ways="\n  ".join(ways)))
    return path


@pytest.mark.parametrize("number", range(1, 6))
def test_every_style_builds_a_complete_town(towns_dir, number):
    town = towns_dir / f"town{number:02d}"
    info = read_town(town)
    assert info.style == STYLE_ORDER[number - 1]
    stats = info.stats
    assert stats["sidewalk_km"] > 1.0
    assert stats["crossings"] > 10
    assert stats["traffic_lights"] >= 3
    routes = stats["routes"]
    assert routes["passenger"] > 50 and routes["pedestrians"] > 50
    # routes cover the whole demand span, so traffic lasts for many minutes
    duration = info.recipe.demand.duration_s
    departs = [
        float(d)
        for d in re.findall(r'depart="([\d.]+)"', (town / ROUTE_FILE.format(kind="passenger")).read_text())
    ]
    assert max(departs) > 0.8 * duration
    walks = (town / ROUTE_FILE.format(kind="pedestrians")).read_text()
    assert "<walk " in walks


def test_styles_differ_in_character(towns_dir):
    stats = {read_town(t).style: read_town(t).stats for t in sorted(towns_dir.iterdir())}
    assert stats["boulevard"]["max_lanes"] == 3
    assert stats["downtown"]["signalised_junctions"] == stats["downtown"]["junctions"]
    assert stats["suburb"]["traffic_lights"] < 0.5 * stats["suburb"]["junctions"]
    # old town: small blocks (many junctions per km2) and one-way streets
    density = {name: s["junctions"] / s["area_km2"] for name, s in stats.items()}
    assert density["oldtown"] == max(density.values())
    net = read_network(towns_dir / "town05" / NET_FILE)
    pairs = {(e.from_junction, e.to_junction) for e in net.road_edges()}
    assert any((b, a) not in pairs for a, b in pairs)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_same_seed_gives_byte_identical_files(towns_dir, tmp_path):
    # town05 (old town) exercises our own random plain-XML generator as well as SUMO's
    specs = [s for s in plan_towns(5, seed=0) if s.id in ("town01", "town05")]
    build_towns(specs, tmp_path, workers=2)
    for spec in specs:
        assert _files(tmp_path / spec.id) == _files(towns_dir / spec.id)


def test_another_seed_gives_another_town(towns_dir, tmp_path):
    spec = plan_towns(5, seed=1)[4]
    build_town(spec, tmp_path)
    assert (tmp_path / "town05" / NET_FILE).read_bytes() != (towns_dir / "town05" / NET_FILE).read_bytes()


def test_rerun_keeps_complete_towns_and_refuses_other_recipes(tmp_path):
    spec = plan_towns(5, seed=0)[4]
    _, built = build_town(spec, tmp_path)
    assert built
    stamp = (tmp_path / "town05" / TOWN_JSON).stat().st_mtime_ns
    _, built = build_town(spec, tmp_path)
    assert not built
    assert (tmp_path / "town05" / TOWN_JSON).stat().st_mtime_ns == stamp
    other = plan_towns(5, seed=3)[4]
    with pytest.raises(FileExistsError, match="--overwrite"):
        build_town(other, tmp_path)
    assert read_town(tmp_path / "town05").seed == spec.seed  # untouched
    info, built = build_town(other, tmp_path, overwrite=True)
    assert built and read_town(tmp_path / "town05").seed == other.seed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["town05"]


def test_imported_sumo_network_builds(tmp_path):
    source = SUMO_GAME / "fkk_in" / "ingolstadt.net.xml.gz"
    [spec] = plan_towns(0, imports=[source])
    info, _ = build_town(spec, tmp_path)
    assert spec.id == "town01"
    assert info.source["file"] == "ingolstadt.net.xml.gz"
    assert info.stats["road_km"] > 1.0 and info.stats["sidewalk_km"] > 0.5
    assert info.stats["routes"]["passenger"] > 0


def test_imported_osm_file_builds_with_sidewalks_and_crossings(tmp_path):
    osm = _tiny_osm(tmp_path / "blocks.osm")
    [spec] = plan_towns(0, imports=[osm], import_style="suburb")
    out = tmp_path / "out"
    out.mkdir()
    info, _ = build_town(spec, out)
    assert info.style == "suburb"
    net = read_network(out / spec.id / NET_FILE)
    assert net.sidewalk_lanes() and net.crossings
    assert 0.7 < net.stats()["road_km"] < 3.0  # 6 streets of about 400 m
    assert (out / spec.id / "source.osm").read_bytes() == osm.read_bytes()


def test_import_that_is_not_a_network_fails_and_leaves_nothing(tmp_path):
    bad = tmp_path / "notes.net.xml"
    bad.write_text("<notes><note>hello</note></notes>\n")
    out = tmp_path / "out"
    out.mkdir()
    [spec] = plan_towns(0, imports=[bad])
    with pytest.raises(ValueError, match="notes.net.xml could not be converted"):
        build_town(spec, out)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize(
    "name, message",
    [
        ("missing.net.xml", "does not exist"),
        ("picture.png", "neither a SUMO network nor an OpenStreetMap file"),
    ],
)
def test_bad_import_file_is_named(tmp_path, name, message):
    path = tmp_path / name
    if name.endswith(".png"):
        path.write_bytes(b"\x89PNG")
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        plan_towns(1, imports=[path])


def test_zero_towns_without_imports_is_refused():
    with pytest.raises(ValueError, match="0 towns"):
        plan_towns(0)


def test_missing_sumo_binaries_say_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(sumo, "sumo_home", lambda: tmp_path)
    with pytest.raises(sumo.SumoError, match="make setup"):
        build_towns(plan_towns(1), tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []
