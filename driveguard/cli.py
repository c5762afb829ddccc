"""The `driveguard` command: train the restorers, describe and benchmark them."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from simdata import __version__
from simdata.cli import positive_int, size_arg, with_defaults_shown


def config_from_args(config_class, args: argparse.Namespace):
    """A run's config dataclass from the parsed flags of the same names (the others keep
    their defaults), so a field gains a flag by adding the flag alone."""
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(config_class) if hasattr(args, f.name)}
    return config_class(**given)


def _cmd_train(args: argparse.Namespace) -> int:
    from driveguard.train import TrainConfig, train

    cfg = config_from_args(TrainConfig, args)
    metrics = train(cfg, resume=args.resume, progress=not args.quiet)
    if "1" not in metrics:
        return 0  # a non-zero torchrun rank: rank 0 validates and reports
    summary = {"images_per_s": round(metrics["images_per_s"], 1)}
    for level in range(1, 5):
        m = metrics[str(level)]
        summary[f"level{level}"] = {k: round(m[k], 4) for k in ("psnr", "ssim", "median_psnr", "median_ssim")}
    print(json.dumps(summary))
    return 0


def _cmd_train_seg(args: argparse.Namespace) -> int:
    from driveguard.segment import SegConfig, train_seg

    cfg = config_from_args(SegConfig, args)
    metrics = train_seg(cfg, resume=args.resume, progress=not args.quiet)
    print(
        json.dumps(
            {
                "val_miou": round(metrics["miou"], 4),
                "val_pixel_accuracy": round(metrics["pixel_accuracy"], 4),
                "images_per_s": round(metrics["images_per_s"], 1),
            }
        )
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from driveguard.evaluate import evaluate

    evaluate(
        args.data,
        args.runs,
        args.seg,
        args.out,
        frames=args.frames,
        device=args.device,
        attacks=args.attacks,
        cross_profile=args.cross_profile,
        progress=not args.quiet,
        detector=args.detector,
    )
    print((Path(args.out) / "table.md").read_text(encoding="utf-8").split("\n## ")[0])
    return 0


def _cmd_train_detect(args: argparse.Namespace) -> int:
    from driveguard.detect import DetectConfig, train_detector

    cfg = config_from_args(DetectConfig, args)
    metrics = train_detector(cfg, progress=not args.quiet)
    print(json.dumps({k: round(v, 4) for k, v in metrics.items()}))
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from driveguard.calibrate import calibrate, format_table

    rows = calibrate(args.data, frames=args.frames, progress=not args.quiet)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(rows, indent=1, default=float) + "\n", encoding="utf-8")
    for average in ("levels 1-4", "levels 0-4"):
        print(format_table(rows, average, top=args.top))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from driveguard.models import MODELS, count_parameters, get_model, multiply_adds

    w, h = args.size
    print(f"{'model':6s} {'parameters':>11s} {'multiply-adds at ' + f'{w}x{h}':>26s}")
    for name in MODELS:
        model = get_model(name)
        print(f"{name:6s} {count_parameters(model):11,d} {multiply_adds(model, w, h) / 1e9:23.2f} G")
    return 0


def _cmd_restore(args: argparse.Namespace) -> int:
    from driveguard.restore import restore

    report = restore(
        args.input,
        args.out,
        run=args.run,
        onnx=args.onnx,
        attack=args.attack,
        attacks=args.attacks,
        side_by_side=args.side_by_side,
        seg=args.seg,
        seed=args.seed,
        device=args.device,
        progress=not args.quiet,
    )
    print(json.dumps(report))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from driveguard.restore import export

    print(f"wrote {export(args.run, args.out)}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from driveguard import bench
    from driveguard.bench import format_report, format_train_report, run_bench, train_bench

    if args.env:
        result = bench.env_bench(
            args.env,
            run=args.run,
            onnx=args.onnx,
            town=args.town,
            level=args.level,
            size=args.size,
            steps=args.steps,
            repeats=args.repeats,
        )
        print(bench.format_env_report(result))
        return 0
    if args.train:
        if not args.data:
            raise ValueError("--train needs --data DIR: training images/s includes making samples from it")
        print(format_train_report(train_bench(args.data, steps=args.steps, repeats=args.repeats)))
        return 0
    print(format_report(run_bench(*args.size)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="driveguard", description="Restore attacked camera frames with the DriveGuard autoencoders."
    )
    parser.add_argument("--version", action="version", version=f"driveguard {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("train", help="train AE, SCAE or STAE on a simdata dataset")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="folder for checkpoints and the log")
    p.add_argument("--model", default="stae", help="ae, scae or stae (default stae)")
    p.add_argument("--loss", default="ssim-mse", help="mse, ssim or ssim-mse (default ssim-mse)")
    p.add_argument("--epochs", type=positive_int, default=24, help="default 24; the paper trained 200")
    p.add_argument("--max-steps", type=int, default=0, metavar="N", help="stop after N steps (0: all epochs)")
    p.add_argument("--batch-size", type=positive_int, default=8, help="samples per step")
    p.add_argument("--crop", type=size_arg, default=(256, 128), metavar="WxH", help="training crop size")
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the schedule's)")
    p.add_argument(
        "--schedule",
        default="cosine",
        help="cosine: warm-up then cosine, peak 4e-3 (default); paper: constant 1e-4",
    )
    p.add_argument("--warmup", type=float, default=0.05, help="share of steps warming up (default 0.05)")
    p.add_argument("--attacks", default="paper", help="attack profile: paper (default) or strong")
    p.add_argument("--seed", type=int, default=0, help="seed of weights, crops and attacks")
    p.add_argument("--val-frames", type=positive_int, default=24, metavar="N", help="val frames per level")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes making samples ahead of the step (0: none; default: the cores beyond 2, up to 4)",
    )
    p.add_argument(
        "--precision",
        default="auto",
        help="auto (bf16 where the CPU has it natively, fp16 on CUDA), fp32, bf16",
    )
    p.add_argument(
        "--cityscapes", metavar="DIR", help="also train on a Cityscapes folder (leftImg8bit[_sequence])"
    )
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
    p = sub.add_parser("train-seg", help="train the segmentation model on clean train frames")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="folder for checkpoints and the log")
    p.add_argument("--epochs", type=positive_int, default=12, help="passes over the train frames")
    p.add_argument("--max-steps", type=int, default=0, metavar="N", help="stop after N steps (0: all epochs)")
    p.add_argument("--batch-size", type=positive_int, default=8, help="crops per step")
    p.add_argument("--crop", type=size_arg, default=(256, 128), metavar="WxH", help="training crop size")
    p.add_argument("--lr", type=float, default=3e-3, help="peak of the warm-up + cosine schedule")
    p.add_argument(
        "--balance", type=float, default=0.5, help="class weights (pixel share)^-BALANCE; 0: unweighted"
    )
    p.add_argument(
        "--quality",
        type=float,
        default=0.5,
        help="probability of a blur and of a contrast change on each training crop (0: none)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of weights and crops")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_seg)
    p = sub.add_parser("eval", help="every method on the test town at levels 0-4: table.md, JSON, CSV, grid")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--runs", nargs="*", default=[], metavar="RUN_DIR", help="trained restorers to compare")
    p.add_argument("--seg", required=True, metavar="SEG_RUN", help="a `driveguard train-seg` run")
    p.add_argument(
        "--out",
        required=True,
        metavar="RESULTS_DIR",
        help="folder for table.md, results.json, .csv and grid.png",
    )
    p.add_argument("--frames", type=positive_int, default=40, help="test frames per level (default 40)")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    p.add_argument(
        "--attacks",
        help="attack profile, paper or strong (default: the one the restorers were trained under)",
    )
    p.add_argument(
        "--cross-profile",
        action="store_true",
        help="allow restorers trained under another profile than --attacks (or than each other)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--detector", metavar="DETECT_RUN", help="a `driveguard train-detect` run: AUROC and gated rows"
    )
    p.set_defaults(func=_cmd_eval)
    p = sub.add_parser("train-detect", help="train the attack detector: P(attacked) and a level per frame")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset made by `simdata generate`")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="folder for checkpoints and the log")
    p.add_argument("--steps", type=positive_int, default=3000, help="training steps")
    p.add_argument("--batch-size", type=positive_int, default=16, help="crops per step")
    p.add_argument("--crop", type=size_arg, default=(256, 128), metavar="WxH", help="training crop size")
    p.add_argument("--attacks", default="paper", help="attack profile to detect: paper or strong")
    p.add_argument("--seed", type=int, default=0, help="seed of weights, crops and attacks")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_detect)
    p = sub.add_parser(
        "calibrate", help="rank readings of the paper's attack table by how close its filter rows come"
    )
    p.add_argument(
        "--data", required=True, metavar="DIR", help="a dataset made by `simdata generate` (its val town)"
    )
    p.add_argument("--frames", type=positive_int, default=16, help="val frames per level (default 16)")
    p.add_argument("--top", type=positive_int, default=10, help="rows to print per ranking (default 10)")
    p.add_argument("--out", metavar="FILE.json", help="also write every candidate's scores here")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_calibrate)
    p = sub.add_parser("restore", help="restore an episode, a folder of images or a video: PNGs or an MP4")
    p.add_argument(
        "--input", required=True, metavar="IN", help="an episode folder, a folder of images or a video"
    )
    p.add_argument("--out", required=True, metavar="OUT", help="a folder for PNGs, or FILE.mp4")
    p.add_argument("--run", metavar="RUN_DIR", help="a `driveguard train` run")
    p.add_argument("--onnx", metavar="FILE.onnx", help="an exported restorer, run on ONNX Runtime (no torch)")
    p.add_argument(
        "--attack", type=int, choices=range(5), metavar="LEVEL", help="attack each frame first (0-4)"
    )
    p.add_argument("--attacks", help="attack profile for --attack (default: the restorer's)")
    p.add_argument("--side-by-side", action="store_true", help="write attacked | restored | clean")
    p.add_argument(
        "--seg",
        metavar="SEG_RUN",
        help="with --side-by-side: each panel above its segmentation (a train-seg run)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --attack")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (torch only)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_restore)
    p = sub.add_parser("export", help="a restorer as ONNX (dynamic height and width), checked")
    p.add_argument("--run", required=True, metavar="RUN_DIR", help="a `driveguard train` run")
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="the ONNX file to write")
    p.set_defaults(func=_cmd_export)
    p = sub.add_parser("info", help="parameters and multiply-adds of every model")
    p.add_argument("--size", type=size_arg, default=(512, 256), metavar="WxH", help="frame size")
    p.set_defaults(func=_cmd_info)
    p = sub.add_parser("bench", help="restoration frames/s for every model and the filters")
    p.add_argument("--size", type=size_arg, default=(512, 256), metavar="WxH", help="frame size")
    p.add_argument(
        "--train", action="store_true", help="training images/s instead (STAE, 256x128 crops, batch 8)"
    )
    p.add_argument("--data", metavar="DIR", help="the dataset to make training samples from (with --train)")
    p.add_argument(
        "--steps", type=positive_int, default=30, help="timed steps per run (with --train or --env)"
    )
    p.add_argument("--repeats", type=positive_int, default=3, help="runs per setup (with --train or --env)")
    p.add_argument(
        "--env",
        choices=("town", "highway3d"),
        help="steps/s of simdata/Town-v0 or Highway3D-v0 plain, attacked and guarded, with PSNR (--size "
        "applies; 256x128 is what the README reports)",
    )
    p.add_argument("--run", metavar="RUN_DIR", help="the restorer of --env (a `driveguard train` run)")
    p.add_argument("--onnx", metavar="FILE.onnx", help="or an exported restorer, on ONNX Runtime")
    p.add_argument("--town", metavar="TOWN_DIR", help="the town of --env town (default: a fresh downtown)")
    p.add_argument(
        "--level", type=int, choices=range(5), default=3, metavar="LEVEL", help="attack level of --env"
    )
    p.set_defaults(func=_cmd_bench)
    return with_defaults_shown(parser)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        out = getattr(args, "out", None)
        if args.command in ("train", "train-seg", "eval") and out and Path(out).is_file():
            raise NotADirectoryError(f"{out} is a file; give a folder to --out")
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError) as err:
        print(f"driveguard {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
