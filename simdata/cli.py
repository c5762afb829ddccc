"""The `simdata` command: build towns (and, as they land, record, generate, check, view, bench)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from simdata import __version__
from simdata.dataset.config import GenerateConfig, RecordConfig
from simdata.flags import (
    config_flags,
    config_from_args,
    field_default,
    non_negative_int,
    positive_float,
    positive_int,
    size_arg,
    with_defaults_shown,
)
from simdata.render.antialias import ANTIALIAS_MODES
from simdata.town.recipe import styles
from simdata.town.sumo import SumoError

log = logging.getLogger("simdata")


def _size(config_class) -> tuple[int, int]:
    """A config's (width, height) defaults, for its --size flag."""
    return field_default(config_class, "width"), field_default(config_class, "height")


def _cmd_styles(args: argparse.Namespace) -> int:
    from simdata.town.recipe import STYLE_ORDER

    for name, recipe in styles().items():
        # the five SUMO styles give town01..town05; the others are only built when asked for by --style
        town = f"town{STYLE_ORDER.index(name) + 1:02d}" if name in STYLE_ORDER else "--style"
        print(f"{town:8s} {name:10s} {recipe.network.generator:7s} {recipe.description}")
    return 0


def _cmd_towns(args: argparse.Namespace) -> int:
    from simdata.town.build import build_towns, plan_towns

    if args.towns is None and not args.imports:
        raise ValueError("say how many towns to build with --towns N (N >= 1), or give --import FILE")
    specs = plan_towns(
        args.towns or 0,
        seed=args.seed,
        styles=args.style,
        imports=[Path(p) for p in args.imports],
        import_style=args.import_style,
    )
    start = time.perf_counter()
    built_count = 0
    with tqdm(total=len(specs), desc="towns", unit="town", disable=True if args.quiet else None) as bar:

        def done(info, built: bool) -> None:
            nonlocal built_count
            built_count += built
            bar.set_postfix_str(f"{info.id} {'built' if built else 'kept'}")
            bar.update(1)

        infos = build_towns(
            specs, Path(args.out), overwrite=args.overwrite, workers=args.workers, on_done=done
        )
    elapsed = time.perf_counter() - start
    if not args.quiet:
        header = (
            f"{'town':8s} {'style':10s} {'road km':>8s} {'junct.':>7s} {'lights':>7s} "
            f"{'cross.':>7s} {'lanes':>5s} {'km2':>6s} {'vehicles':>9s} {'persons':>8s}"
        )
        print(header)
        for info in infos:
            s = info.stats
            routes = s.get("routes", {})
            vehicles = sum(v for k, v in routes.items() if k != "pedestrians")
            print(
                f"{info.id:8s} {info.style:10s} {s['road_km']:8.2f} {s['junctions']:7d} "
                f"{s['traffic_lights']:7d} {s['crossings']:7d} {s['max_lanes']:5d} "
                f"{s['area_km2']:6.2f} {vehicles:9d} {routes.get('pedestrians', 0):8d}"
            )
        print(
            f"{built_count} built, {len(infos) - built_count} already complete, "
            f"in {elapsed:.1f} s -> {args.out}"
        )
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from simdata.dataset.record import record_episode
    from simdata.world.kinds import load_world

    config = config_from_args(RecordConfig, args, width=args.size[0], height=args.size[1])
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FileExistsError(
            f"{out} already exists; choose another --out, or pass --overwrite "
            "to replace it once the new episode is complete"
        )
    world = load_world(Path(args.town))
    with tqdm(total=config.frames, desc="frames", unit="frame", disable=True if args.quiet else None) as bar:
        path = record_episode(args.town, out, config, world=world, on_frame=lambda _i: bar.update(1))
    if not args.quiet:
        print(f"wrote {config.frames} frames to {path}")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from simdata.dataset.generate import generate

    config = config_from_args(
        GenerateConfig, args, width=args.size[0], height=args.size[1], styles=tuple(args.style)
    )
    start = time.perf_counter()
    bars: list[tqdm] = []  # made once the plan is known, so no empty bar shows while towns build

    def plan(total: int, todo: int) -> None:
        if todo:
            bars.append(
                tqdm(
                    total=todo,
                    desc="frames",
                    unit="frame",
                    disable=True if args.quiet else None,
                    smoothing=0.05,
                )
            )
        if not args.quiet and todo < total:
            tqdm.write(
                f"{(total - todo) // config.frames_per_episode} complete episode(s) kept; "
                f"{todo // config.frames_per_episode} to record"
            )

    try:
        info = generate(
            config,
            args.out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            overwrite=args.overwrite,
            on_frames=lambda n: bars[-1].update(n),
            on_plan=plan,
        )
    finally:
        for bar in bars:
            bar.close()
    elapsed = time.perf_counter() - start
    if not args.quiet:
        frames = info.totals["frames"]
        print("splits: " + ", ".join(f"{s} {', '.join(t) or '-'}" for s, t in info.splits.items()))
        print(
            "frames: "
            + ", ".join(f"{s} {n}" for s, n in frames.items())
            + f"; {sum(frames.values())} in {elapsed:.0f} s -> {args.out}"
        )
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from simdata.dataset.check import check_dataset, format_report

    with tqdm(desc="episodes", unit="episode", disable=True if args.quiet else None) as bar:
        report = check_dataset(args.dir, on_episode=lambda: bar.update(1))
    print(format_report(report))
    return 0 if report.ok else 1


def _cmd_view(args: argparse.Namespace) -> int:
    if args.rerun:
        from simdata.dataset.rrd import write_recording

        name = args.episode.replace("/", "_") if args.episode else "dataset"
        out = Path(args.out) if args.out else Path(args.dir) / "view" / f"{name}.rrd"
        logged = write_recording(args.dir, out, episode=args.episode)
        print(
            f"{sum(logged.values())} frames of {len(logged)} episode(s) -> {out} (open it with: rerun {out})"
        )
        return 0
    from simdata.dataset.view import view

    written = view(args.dir, episode=args.episode, out=args.out)
    for key, path in written.items():
        print(f"{key}: {path}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from simdata.dataset.export import export

    counts = export(args.dir, args.out, args.format)
    frames = ", ".join(f"{split} {n}" for split, n in counts.items())
    print(f"{args.format}: {frames} frames -> {args.out}")
    return 0


def _cmd_actors(args: argparse.Namespace) -> int:
    from simdata.dataset.gallery import render_actors

    path = render_actors(Path(args.town), Path(args.out), size=args.size)
    if not args.quiet:
        print(f"wrote {path}")
    return 0


def _cmd_gallery(args: argparse.Namespace) -> int:
    from simdata.dataset.gallery import render_gallery

    paths = render_gallery(
        Path(args.town), Path(args.out), size=args.size, seed=args.seed, presets=args.preset or None
    )
    if not args.quiet:
        print(f"wrote {len(paths)} pictures to {args.out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from simdata.bench import format_env_report, format_report, run_bench, run_env_bench

    if args.env is not None:
        result = run_env_bench(args.env, size=args.size, steps=args.frames, scenario=args.scenario)
        print(format_env_report(result))
        return 0
    result = run_bench(
        size=args.size,
        frames=args.frames,
        town_dir=Path(args.town) if args.town else None,
        weather=args.weather,
        antialias=args.antialias,
        workers=args.workers,
    )
    print(format_report(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="simdata", description="Synthetic driving data: SUMO towns rendered in 3D."
    )
    parser.add_argument("--version", action="version", version=f"simdata {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what is done")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("styles", help="list the town styles")
    p.set_defaults(func=_cmd_styles)

    p = sub.add_parser(
        "towns",
        help="build towns: SUMO networks and traffic routes",
        description="Build towns into DIR/townNN. town01..town05 take the five "
        "styles in order; later towns reuse them with new seeds. "
        "Complete towns are kept on a rerun.",
    )
    p.add_argument("--towns", type=positive_int, metavar="N", help="how many towns to generate")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to build the towns in")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="S", help="base seed (default 0)")
    p.add_argument(
        "--style",
        action="append",
        default=[],
        metavar="NAME",
        help="only these styles, cycled (repeatable; see `simdata styles`)",
    )
    p.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="FILE",
        help="also make a town from a SUMO .net.xml or OpenStreetMap .osm file "
        "(repeatable); numbered after the generated towns",
    )
    p.add_argument(
        "--import-style",
        default="downtown",
        metavar="NAME",
        help="style whose roadside and traffic numbers imported towns use (default downtown)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=min(2, os.cpu_count() or 1),
        metavar="W",
        help="towns built at once (default: 2 or the core count)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace towns in DIR that were built from another recipe or seed",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_cmd_towns)

    p = sub.add_parser(
        "record",
        help="record one episode of a town in the dataset format",
        description="Run a town's traffic with an ego car and write one episode: "
        "RGB, labels, depth and per-frame metadata.",
    )
    p.add_argument("--town", required=True, metavar="TOWN_DIR", help="a folder built by `simdata towns`")
    p.add_argument("--out", required=True, metavar="EPISODE_DIR", help="the episode folder to write")
    config_flags(
        p,
        RecordConfig,
        {
            "frames": dict(type=positive_int, metavar="N", help="frames"),
            "fps": dict(type=positive_float, help="frames per second"),
        },
    )
    p.add_argument("--size", type=size_arg, default=_size(RecordConfig), metavar="WxH", help="frame size")
    config_flags(
        p,
        RecordConfig,
        {
            "fov_deg": dict(type=positive_float, help="horizontal field of view"),
            "weather": dict(
                metavar="PRESET|dynamic", help="a preset such as ClearNoon or HardRainNight, or dynamic"
            ),
            "seed": dict(type=non_negative_int, metavar="S", help="traffic, ego route and weather seed"),
            "warmup_s": dict(type=float, help="traffic seconds before frame 0"),
            "antialias": dict(
                choices=ANTIALIAS_MODES,
                help="anti-aliasing of RGB: fxaa, msaa (4x multisampling; twice the colour pass on a CPU), "
                "none. Labels, depth and instances are exact whichever",
            ),
        },
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing episode folder")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser(
        "gallery",
        help="one view under every weather preset: RGB | labels | depth",
        description="Render the same traffic and ego pose under each weather preset, "
        "one PNG per preset (labels and depth are identical across them).",
    )
    p.add_argument("--town", required=True, metavar="TOWN_DIR", help="a folder built by `simdata towns`")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for one PNG per preset")
    p.add_argument("--size", type=size_arg, default=(512, 256), metavar="WxH", help="of each view")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="S", help="traffic and ego pose seed")
    p.add_argument("--preset", action="append", metavar="NAME", help="only these presets (repeatable)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_gallery)

    p = sub.add_parser(
        "actors",
        help="each vehicle type and people standing and mid-stride, RGB over labels, in one PNG",
    )
    p.add_argument("--town", required=True, metavar="TOWN_DIR", help="a folder built by `simdata towns`")
    p.add_argument("--out", required=True, metavar="FILE.png", help="the PNG to write")
    p.add_argument("--size", type=size_arg, default=(256, 160), metavar="WxH", help="of each view")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_actors)

    p = sub.add_parser(
        "generate",
        help="a whole dataset: towns, episodes, town-wise splits",
        description="Build towns and record episodes into DIR (dataset format v2). "
        "Reruns skip complete episodes; the last town is test, the one "
        "before it val, the rest train.",
    )
    config_flags(
        p,
        GenerateConfig,
        {
            "towns": dict(
                type=positive_int, metavar="N", help="towns to build; the last is test, the one before it val"
            )
        },
    )
    p.add_argument("--out", required=True, metavar="DIR", help="the dataset folder")
    config_flags(
        p,
        GenerateConfig,
        {
            "episodes_per_town": dict(type=positive_int, metavar="E", help="episodes recorded in each town"),
            "frames_per_episode": dict(type=positive_int, metavar="F", help="frames of each episode"),
            "fps": dict(type=positive_float, help="frames per second of sim time"),
        },
    )
    p.add_argument("--size", type=size_arg, default=_size(GenerateConfig), metavar="WxH", help="frame size")
    config_flags(
        p,
        GenerateConfig,
        {
            "seed": dict(type=non_negative_int, metavar="S", help="base seed of towns and episodes"),
            "dynamic_fraction": dict(
                type=float, metavar="P", help="share of episodes with dynamic weather; the rest use presets"
            ),
            "warmup_s": dict(type=float, help="traffic seconds before frame 0"),
        },
    )
    p.add_argument(
        "--style",
        action="append",
        default=[],
        metavar="NAME",
        help="town styles, cycled over the towns (repeatable; default the five SUMO styles); "
        "motorway and roundabout are highway-env scenes",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        metavar="W",
        help="episodes recorded at once (default: the number of cores)",
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes, or Ray tasks (the [ray] extra)",
    )
    p.add_argument("--address", metavar="ADDR", help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset made with other settings")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("check", help="validate a dataset and print its statistics")
    p.add_argument("dir", metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument(
        "-q", "--quiet", action="store_true", help="only the verdict: no progress bar or statistics"
    )
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "view",
        help="an H.264 MP4 per episode and an HTML page for the dataset, or a Rerun recording",
    )
    p.add_argument("dir", metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--episode", metavar="TOWN/EPISODE", help="only this episode")
    p.add_argument(
        "--out",
        metavar="PATH",
        help="folder (or FILE.mp4 with --episode, FILE.rrd with --rerun); default DIR/view",
    )
    p.add_argument(
        "--rerun",
        action="store_true",
        help="write a Rerun recording instead (RGB, labels, depth, instances, camera, 3D boxes, roads, "
        "weather; the [rerun] extra): DIR/view/dataset.rrd, or TOWN_EPISODE.rrd with --episode",
    )
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "export",
        help="a dataset in another layout: Cityscapes' leftImg8bit, leftImg8bit_sequence and gtFine",
        description="Write DIR in Cityscapes' folders and names, towns as cities in their splits, with "
        "Cityscapes label ids, instance ids and colours (see simdata/export.py for the class mapping).",
    )
    p.add_argument("dir", metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--format", choices=("cityscapes",), default="cityscapes", help="the layout to write")
    p.add_argument("--out", required=True, metavar="OUT", help="a new folder to write it into")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("bench", help="frames per second of sim + render, per stage")
    p.add_argument("--size", type=size_arg, default=(512, 256), metavar="WxH", help="frame size")
    p.add_argument("--frames", type=positive_int, default=100, metavar="N", help="frames timed per run")
    p.add_argument("--town", metavar="TOWN_DIR", help="a built town (default: a fresh downtown)")
    p.add_argument("--weather", default="ClearNoon", metavar="PRESET", help="weather preset")
    p.add_argument(
        "--antialias",
        choices=ANTIALIAS_MODES,
        default="fxaa",
        help="anti-aliasing of RGB, as `simdata record --antialias` (default fxaa)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        metavar="W",
        help="loops at once, one process each, as `simdata generate --workers W` records "
        "episodes; adds the frames/s of them all (the machine's rate)",
    )
    p.add_argument(
        "--env",
        choices=("town", "highway3d"),
        help="time environment steps of simdata/Town-v0 or simdata/Highway3D-v0 instead (--frames steps)",
    )
    p.add_argument(
        "--scenario",
        default="highway",
        metavar="NAME",
        help="the highway-env scenario of --env highway3d (default highway; e.g. highway-fast)",
    )
    p.set_defaults(func=_cmd_bench)
    return with_defaults_shown(parser)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ValueError, OSError, SumoError, RuntimeError) as err:
        print(f"simdata {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"simdata {args.command}: interrupted; complete towns are kept, rerun to finish", file=sys.stderr
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
