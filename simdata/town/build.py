"""Builds towns: SUMO networks with sidewalks, crossings and lights, plus vehicle and person routes.

A town folder holds everything SUMO needs to simulate it, and a town.json with the recipe,
seed and statistics. Folders appear under their final name only once complete, and the same
recipe and seed give byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simdata import __version__, seeds
from simdata.folders import move_into_place, staging_dir
from simdata.town import highway, sumo
from simdata.town.info import HIGHWAY_ENV, SUMO, TOWN_JSON, TownInfo
from simdata.town.network import read_network
from simdata.town.plainnet import write_plain
from simdata.town.recipe import (
    VEHICLE_CLASSES,
    NetworkRecipe,
    Recipe,
    get_style,
    style_for,
    town_id,
    town_seed,
)

log = logging.getLogger(__name__)

NET_FILE = "net.net.xml"
SUMOCFG_FILE = "town.sumocfg"
VTYPES_FILE = "vtypes.add.xml"
NODES_FILE = "plain.nod.xml"
EDGES_FILE = "plain.edg.xml"
ROUTE_FILE = "{kind}.rou.xml"
IMPORT_SUFFIXES = (".net.xml", ".net.xml.gz", ".osm", ".osm.xml", ".osm.gz", ".osm.xml.gz")

# Vehicle types, one per kind. Sizes are SUMO's defaults for the class; colours are chosen
# per vehicle by the world builder, so none is set here.
VTYPES = {
    "passenger": dict(
        vClass="passenger",
        length="4.6",
        width="1.8",
        height="1.5",
        minGap="2.0",
        speedFactor="normc(1,0.1,0.8,1.2)",
    ),
    "van": dict(vClass="delivery", length="5.8", width="2.0", height="2.5", minGap="2.0"),
    "bus": dict(vClass="bus", length="12.0", width="2.5", height="3.2", minGap="2.5"),
    "truck": dict(vClass="truck", length="8.5", width="2.45", height="3.4", minGap="2.5"),
    # two-wheelers: the box holds the rider too
    "motorcycle": dict(vClass="motorcycle", length="2.2", width="0.9", height="1.6", minGap="1.5"),
    "bicycle": dict(vClass="bicycle", length="1.8", width="0.65", height="1.75", minGap="1.0"),
}
PERSON_VTYPE = dict(vClass="pedestrian", length="0.3", width="0.55", height="1.75")


@dataclass(frozen=True)
class TownSpec:
    """What to build: a town id, its style recipe, its seed, and an optional imported network."""

    id: str
    recipe: Recipe
    seed: int
    source: Path | None = None

    def identity(self) -> dict[str, Any]:
        """What makes two builds the same build (compared on rerun)."""
        out: dict[str, Any] = {
            "id": self.id,
            "style": self.recipe.name,
            "seed": self.seed,
            "recipe": self.recipe.to_dict(),
            "generator": __version__,
        }
        if self.source is not None:
            out["source"] = {"file": self.source.name, "sha256": _sha256(self.source)}
        return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def import_kind(path: Path) -> str:
    """ "net" or "osm" for a network file given to --import; raises for anything else."""
    if not path.exists():
        raise FileNotFoundError(
            f"import file {path} does not exist; give a SUMO .net.xml or an OpenStreetMap .osm file"
        )
    if not path.is_file():
        raise ValueError(f"import file {path} is not a file")
    name = path.name.lower()
    if not name.endswith(IMPORT_SUFFIXES):
        raise ValueError(
            f"import file {path} is neither a SUMO network nor an OpenStreetMap "
            f"file; expected a name ending in one of {', '.join(IMPORT_SUFFIXES)}"
        )
    return "net" if ".net.xml" in name else "osm"


def plan_towns(
    n_towns: int,
    seed: int = 0,
    styles: Sequence[str] = (),
    imports: Sequence[Path] = (),
    import_style: str = "downtown",
) -> list[TownSpec]:
    """The towns `simdata towns` builds: n generated towns, then one per imported file.

    Args:
        n_towns: generated towns; town01..town05 take the five styles in registry order
            (or `styles`, cycled), later ones reuse them with new seeds.
        seed: base seed; each town's seed is derived from it and its number.
        styles: restrict generated towns to these style names.
        imports: network files (.net.xml or .osm) to make extra towns from.
        import_style: the style whose roadside and demand numbers imported towns use.
    """
    if n_towns < 0:
        raise ValueError(f"number of towns must be >= 0, got {n_towns}")
    if n_towns == 0 and not imports:
        raise ValueError("asked for 0 towns: give --towns N with N >= 1, or --import FILE")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    recipes = [get_style(name) for name in styles]
    specs = []
    for number in range(1, n_towns + 1):
        recipe = recipes[(number - 1) % len(recipes)] if recipes else get_style(style_for(number))
        specs.append(TownSpec(town_id(number), recipe, town_seed(seed, number)))
    style = get_style(import_style)
    for offset, path in enumerate(imports, start=1):
        import_kind(Path(path))
        number = n_towns + offset
        specs.append(TownSpec(town_id(number), style, town_seed(seed, number), source=Path(path).resolve()))
    return specs


def _common_network_options(net: NetworkRecipe) -> list[str]:
    """Pedestrian infrastructure and junction shape, shared by netgenerate and netconvert."""
    return [
        "--default.sidewalk-width",
        f"{net.sidewalk_width_m}",
        "--default.crossing-width",
        f"{net.crossing_width_m}",
        "--default.junctions.radius",
        f"{net.junction_radius_m}",
        "--sidewalks.guess",
        "--sidewalks.guess.min-speed",
        "0",
        "--sidewalks.guess.max-speed",
        "100",
        "--crossings.guess",
        "--walkingareas",
        "--junctions.corner-detail",
        "5",
        "--no-turnarounds.except-deadend",
    ]


def _generated_network_options(net: NetworkRecipe, seed: int) -> list[str]:
    # plain networks mark their signalised junctions themselves (simdata.town.plainnet.signalised)
    guess = (
        []
        if net.generator == "plain"
        else ["--tls.guess", "--tls.guess.threshold", f"{net.tls_threshold_kmh / 3.6:.4f}"]
    )
    return [
        "--seed",
        str(seed),
        "--default.lanenumber",
        str(net.lanes),
        "--default.speed",
        f"{net.speed_kmh / 3.6:.4f}",
        "--default.lanewidth",
        f"{net.lane_width_m}",
        # SUMO takes the threshold in m/s
        *guess,
        *_common_network_options(net),
    ]


def build_network(spec: TownSpec, folder: Path) -> None:
    """Write the town's network (and any plain-XML inputs it came from) into `folder`."""
    net = spec.recipe.network
    output = folder / NET_FILE
    if spec.source is not None:
        kind = import_kind(spec.source)
        local = folder / (
            "source"
            + spec.source.name[spec.source.name.lower().index(".net.xml" if kind == "net" else ".osm") :]
        )
        shutil.copyfile(spec.source, local)
        if kind == "net":
            args = ["--sumo-net-file", local.name]
        else:
            args = [
                "--osm-files",
                local.name,
                "--geometry.remove",
                "--roundabouts.guess",
                "--ramps.guess",
                "--junctions.join",
                "--tls.guess-signals",
                "--tls.discard-simple",
                "--tls.join",
                "--remove-edges.isolated",
                "--keep-edges.by-vclass",
                "passenger",
            ]
        try:
            sumo.netconvert([*args, *_common_network_options(net)], output)
        except sumo.SumoError as err:
            raise ValueError(
                f"import file {spec.source} could not be converted to a network; "
                f"is it a valid SUMO or OpenStreetMap file?\n{err}"
            ) from err
        return
    layout = net.layout
    options = _generated_network_options(net, spec.seed)
    if net.generator == "grid":
        sumo.netgenerate(
            [
                "--grid",
                "--grid.x-number",
                str(layout.x_number),
                "--grid.y-number",
                str(layout.y_number),
                "--grid.x-length",
                f"{layout.x_length_m}",
                "--grid.y-length",
                f"{layout.y_length_m}",
                "--grid.attach-length",
                f"{layout.attach_length_m}",
                *options,
            ],
            output,
        )
    elif net.generator == "spider":
        sumo.netgenerate(
            [
                "--spider",
                "--spider.arm-number",
                str(layout.arms),
                "--spider.circle-number",
                str(layout.circles),
                "--spider.space-radius",
                f"{layout.ring_spacing_m}",
                *(["--spider.omit-center"] if layout.omit_center else []),
                *options,
            ],
            output,
        )
    elif net.generator == "random":
        sumo.netgenerate(
            [
                "--rand",
                "--rand.iterations",
                str(layout.iterations),
                "--rand.min-distance",
                f"{layout.min_distance_m}",
                "--rand.max-distance",
                f"{layout.max_distance_m}",
                "--rand.connectivity",
                f"{layout.connectivity}",
                "--rand.min-angle",
                f"{layout.min_angle_deg}",
                *options,
            ],
            output,
        )
    elif net.generator == "plain":
        write_plain(net, spec.seed, folder / NODES_FILE, folder / EDGES_FILE)
        sumo.netconvert(["--node-files", NODES_FILE, "--edge-files", EDGES_FILE, *options], output)
    else:  # NetworkRecipe validates the generator, so this is a programming error
        raise AssertionError(f"unhandled generator {net.generator!r}")


def write_vtypes(path: Path) -> None:
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", "<additional>"]
    for kind, attrs in {**VTYPES, "pedestrian": PERSON_VTYPE}.items():
        fields = " ".join(f'{k}="{v}"' for k, v in attrs.items())
        lines.append(f'    <vType id="{kind}" {fields}/>')
    lines.append("</additional>")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def build_demand(spec: TownSpec, folder: Path) -> list[str]:
    """Route files for every vehicle kind with demand, and for pedestrians; returns their names."""
    demand = spec.recipe.demand
    write_vtypes(folder / VTYPES_FILE)
    net = folder / NET_FILE
    common = [
        "--begin",
        "0",
        "--end",
        f"{demand.duration_s}",
        "--random-depart",
        "--random-departpos",
        "--random-arrivalpos",
        "--remove-loops",
        "--additional-files",
        VTYPES_FILE,
    ]
    jobs = []
    for k, (kind, vclass) in enumerate(VEHICLE_CLASSES.items()):
        rate = getattr(demand, f"{kind}_per_hour")
        if rate <= 0:
            continue
        jobs.append(
            (
                kind,
                [
                    *common,
                    "--seed",
                    str(seeds.vehicle_routes(spec.seed, k)),
                    "--insertion-rate",
                    f"{rate}",
                    "--prefix",
                    f"{kind}.",
                    "--vclass",
                    vclass,
                    "--min-distance",
                    f"{demand.min_trip_m}",
                    "--fringe-factor",
                    "3",
                    "--validate",
                    "--trip-attributes",
                    f'type="{kind}" departLane="best" departSpeed="max"',
                ],
            )
        )
    jobs.append(
        (
            "pedestrians",
            [
                *common,
                "--seed",
                str(seeds.town_stream(spec.seed, seeds.PEDESTRIAN_ROUTES)),
                "--pedestrians",
                "--insertion-rate",
                f"{demand.pedestrians_per_hour}",
                "--prefix",
                "ped.",
                "--min-distance",
                f"{demand.min_trip_m / 2}",
                "--trip-attributes",
                'type="pedestrian"',
            ],
        )
    )
    names = [ROUTE_FILE.format(kind=kind) for kind, _ in jobs]
    # randomTrips is a Python process that waits on duarouter: run two at a time.
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(
            pool.map(
                lambda job: sumo.random_trips(job[1], net, folder / ROUTE_FILE.format(kind=job[0])), jobs
            )
        )
    return names


def write_sumocfg(folder: Path, route_files: list[str], step_length_s: float = 0.1) -> None:
    # duarouter copies each used vType into its route file, so vtypes.add.xml is not loaded
    routes = ",".join(route_files)
    text = f"""<?xml version='1.0' encoding='UTF-8'?>
<configuration>
    <input>
        <net-file value="{NET_FILE}"/>
        <route-files value="{routes}"/>
    </input>
    <time>
        <begin value="0"/>
        <step-length value="{step_length_s}"/>
    </time>
    <processing>
        <ignore-route-errors value="true"/>
        <time-to-teleport value="120"/>
        <!-- lane changes take time instead of jumping a lane width in one step -->
        <lanechange.duration value="2"/>
    </processing>
    <report>
        <no-step-log value="true"/>
        <no-warnings value="true"/>
    </report>
</configuration>
"""
    (folder / SUMOCFG_FILE).write_text(text, encoding="utf-8")


def _count_routes(folder: Path, route_files: list[str]) -> dict[str, int]:
    counts = {}
    for name in route_files:
        text = (folder / name).read_text(encoding="utf-8")
        tag = "person" if name.startswith("pedestrians") else "vehicle"
        counts[name.removesuffix(".rou.xml")] = len(re.findall(rf"<{tag}\s", text))
    return counts


def build_highway_scene(spec: TownSpec, folder: Path) -> TownInfo:
    """A highway-env scene into `folder`: its lanes (lanes.json) and town.json; highway-env
    runs its traffic."""
    if spec.source is not None:
        raise ValueError(
            f"style {spec.recipe.name!r} is a highway-env scene; imported networks need a SUMO style"
        )
    layout = spec.recipe.network.layout
    lanes = highway.scene_lanes(layout, seed=spec.seed)
    highway.write_lanes(folder / highway.LANES_FILE, lanes)
    info = spec.identity()
    info["files"] = {"lanes": highway.LANES_FILE}
    info["highway_env"] = {"env_id": highway.env_id(layout.scenario), "config": layout.config()}
    info["stats"] = highway.lanes_stats(lanes)
    (folder / TOWN_JSON).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return TownInfo.from_dict(info)


def build_sumo_town(spec: TownSpec, folder: Path) -> TownInfo:
    """A SUMO town into `folder`: its network, demand, configuration and town.json."""
    build_network(spec, folder)
    network = read_network(folder / NET_FILE)
    if not network.driving_lanes():
        raise ValueError(f"{spec.source or spec.id}: the network has no roads for cars")
    route_files = build_demand(spec, folder)
    write_sumocfg(folder, route_files)
    info = spec.identity()
    info["files"] = {"net": NET_FILE, "sumocfg": SUMOCFG_FILE, "vtypes": VTYPES_FILE, "routes": route_files}
    info["stats"] = {**network.stats(), "routes": _count_routes(folder, route_files)}
    (folder / TOWN_JSON).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return TownInfo.from_dict(info)


# the builder of each kind of town (simdata.town.info.SUMO, HIGHWAY_ENV); a recipe says its kind
BUILDERS = {SUMO: build_sumo_town, HIGHWAY_ENV: build_highway_scene}


def recipe_kind(recipe: Recipe) -> str:
    """The kind of town a recipe makes."""
    return HIGHWAY_ENV if recipe.network.is_highway else SUMO


def build_town(spec: TownSpec, out: Path, overwrite: bool = False) -> tuple[TownInfo, bool]:
    """Build one town into out/<id>, atomically. Returns (town.json, whether it was built).

    A complete town of the same identity is kept as it is; one of another identity is
    refused unless `overwrite`, and is replaced only once the new build has succeeded.
    """
    final = out / spec.id
    if final.exists():
        try:
            stored = json.loads((final / TOWN_JSON).read_text(encoding="utf-8"))
        except (OSError, ValueError):  # no town.json, or not JSON: not a complete town
            stored = None
        if isinstance(stored, dict) and {k: stored.get(k) for k in spec.identity()} == spec.identity():
            return TownInfo.from_dict(stored), False
        if not overwrite:
            raise FileExistsError(
                f"{final} already holds a different town (other recipe, seed or version); "
                "use another --out folder, or pass --overwrite to replace it"
            )
    staging = staging_dir(final)
    try:
        info = BUILDERS[recipe_kind(spec.recipe)](spec, staging)
        move_into_place(staging, final)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return info, True


def check_writable(out: Path) -> None:
    """Create `out` if needed and make sure files can be written there."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as err:
        raise PermissionError(
            f"cannot write to output folder {out}: {err.strerror or err}; choose another folder with --out"
        ) from err


def build_towns(
    specs: Sequence[TownSpec],
    out: Path,
    overwrite: bool = False,
    workers: int = 1,
    on_done: Callable[[TownInfo, bool], None] | None = None,
) -> list[TownInfo]:
    """Build every town in `specs` under `out`, `workers` at a time; returns their town.json."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    check_writable(out)
    sumo.binary("netgenerate")  # fail before any work if SUMO is missing

    def one(spec: TownSpec) -> TownInfo:
        info, built = build_town(spec, out, overwrite=overwrite)
        if on_done is not None:
            on_done(info, built)
        return info

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, specs))
