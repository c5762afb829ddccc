"""The `driveguard` command: train the restorers, describe and benchmark them."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from driveguard.config import RESTORER_CHANNELS, DetectConfig, SegConfig, TrainConfig
from driveguard.memory import keep_freed_memory
from simdata import __version__
from simdata.flags import (
    config_flags,
    config_from_args,
    named_flags,
    non_negative_int,
    positive_int,
    size_arg,
    with_defaults_shown,
)


def float_range(text: str) -> tuple[float, float]:
    """argparse type: LO,HI, such as 0.8,1.6."""
    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI such as 0.8,1.6, got {text!r}") from None
    return low, high


# flags that several commands share (their defaults come from each command's config)
DATA = dict(metavar="DIR", help="a dataset made by `simdata generate`")
OUT = dict(metavar="RUN_DIR", help="folder for checkpoints and the log")
MAX_STEPS = dict(type=int, metavar="N", help="stop after N steps (0: all epochs)")
CROP = dict(type=size_arg, metavar="WxH", help="training crop size")
# the restorers' widths: `driveguard train --channels`, and `info` and `bench` at other widths
WIDTHS = dict(type=positive_int, nargs=4, metavar=("C1", "C2", "C3", "C4"))
WARMUP = dict(type=float, help="share of the steps warming up")
DEVICE = dict(help="auto (CUDA when present), cpu or cuda")
FINISH = {
    "finish_epochs": dict(
        type=non_negative_int,
        metavar="N",
        help=(
            "then N epochs' steps on whole frames (a crops' epoch's steps, "
            "FINISH_BATCH_SIZE frames each), under a second cosine from --finish-lr"
        ),
    ),
    "finish_batch_size": dict(type=positive_int, help="whole frames per step of the finish"),
    "finish_lr": dict(type=float, help="peak learning rate of the whole-frame finish"),
}


def _cmd_train(args: argparse.Namespace) -> int:
    from driveguard.train import TrainConfig, train

    cfg = config_from_args(TrainConfig, args)
    metrics = train(cfg, resume=args.resume, progress=not args.quiet, named=named_flags(args))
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
    metrics = train_seg(cfg, resume=args.resume, progress=not args.quiet, named=named_flags(args))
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
        seed=args.seed,
        device=args.device,
        attacks=args.attacks,
        cross_profile=args.cross_profile,
        progress=not args.quiet,
        detector=args.detector,
        clean_chroma=args.clean_chroma,
        filters=args.filters,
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
        model = get_model(name, channels=tuple(args.channels))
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
        detector=args.detector,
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
    print(format_report(run_bench(*args.size, channels=tuple(args.channels))))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="driveguard", description="Restore attacked camera frames with the DriveGuard autoencoders."
    )
    parser.add_argument("--version", action="version", version=f"driveguard {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("train", help="train AE, SCAE or STAE on a simdata dataset")
    config_flags(
        p,
        TrainConfig,
        {
            "data": DATA,
            "out": OUT,
            "model": dict(help="ae, scae or stae"),
            "loss": dict(help="mse, ssim or ssim-mse"),
            "block_mse": dict(
                type=float,
                metavar="W",
                help="add W x the MSE of 8x8 block means to the loss (holds flat colours; 0: none)",
            ),
            "chroma": dict(
                type=float,
                metavar="W",
                help="add W x the MSE of the chroma (each pixel less its grey) to the loss (0: none)",
            ),
            "relative_chroma": dict(
                type=float,
                metavar="W",
                help="add W x the MSE of 4x4 tiles' chroma over their grey (dark regions' colour; 0: none)",
            ),
            "stem": dict(
                type=positive_int,
                metavar="N",
                help="depthwise filters per RGB channel in the first layer (1: a 3-channel first layer)",
            ),
            "channels": dict(**WIDTHS, help="output channels of encoder layers 1-4, mirrored by the decoder"),
            "epochs": dict(type=positive_int, help="passes over the train frames; the paper trained 200"),
            "max_steps": MAX_STEPS,
            "batch_size": dict(type=positive_int, help="samples per step"),
            "crop": CROP,
            **FINISH,
            "lr": dict(type=float, help="peak learning rate (default: cosine 4e-3, paper 1e-4)"),
            "schedule": dict(help="cosine: warm-up then cosine; paper: the paper's constant rate"),
            "warmup": WARMUP,
            "attacks": dict(help="attack profile"),
            "clean": dict(type=float, metavar="SHARE", help="share of training samples left clean (level 0)"),
            "clean_weight": dict(
                type=float, metavar="W", help="a clean sample's loss counts W attacked samples' (1: alike)"
            ),
            "saturation": dict(
                type=float_range,
                metavar="LO,HI",
                help="scale each training sample's saturation by a factor drawn from LO-HI",
            ),
            "hue": dict(
                type=float,
                metavar="DEG",
                help="turn each training sample's hue by up to DEG degrees either way",
            ),
            "seed": dict(type=non_negative_int, help="seed of weights, crops and attacks"),
            "val_frames": dict(type=positive_int, metavar="N", help="val frames per level"),
            "device": DEVICE,
            "workers": dict(
                type=non_negative_int,
                help="processes making samples ahead of the step (0: none; default: cores beyond 2, up to 4)",
            ),
            "precision": dict(help="auto (bf16 where the CPU has it natively, fp16 on CUDA), fp32, bf16"),
            "cityscapes": dict(
                metavar="DIR", help="also train on this Cityscapes folder (leftImg8bit[_sequence])"
            ),
        },
    )
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
    p = sub.add_parser("train-seg", help="train the segmentation model on clean train frames")
    config_flags(
        p,
        SegConfig,
        {
            "data": DATA,
            "out": OUT,
            "epochs": dict(type=positive_int, help="passes over the train frames"),
            "max_steps": MAX_STEPS,
            "batch_size": dict(type=positive_int, help="crops per step"),
            "crop": CROP,
            "channels": dict(type=positive_int, help="channels of the model past 1/8 resolution"),
            "lr": dict(type=float, help="peak of the warm-up + cosine schedule"),
            "warmup": WARMUP,
            "balance": dict(type=float, help="class weights (pixel share)^-BALANCE; 0: unweighted"),
            "logit_adjust": dict(
                type=float,
                help="at inference, subtract LOGIT_ADJUST * log(class weight) (0: keep the weights' "
                "tilt toward rare classes, 1: take it all out)",
            ),
            "quality": dict(
                type=float,
                help="probability of a blur and of a contrast change per training crop (0: none)",
            ),
            "colour": dict(
                type=float,
                help="probability of a saturation change and small hue turn per training crop (0: none)",
            ),
            "zoom": dict(
                type=float,
                help="training crops at a scale drawn from [1/ZOOM, ZOOM] (1: none)",
            ),
            **FINISH,
            "finish_norms": dict(
                help="batch: the finish's BatchNorm normalises by each batch; running: by its "
                "running statistics, as at inference"
            ),
            "seed": dict(type=non_negative_int, help="seed of weights and crops"),
            "val_frames": dict(type=positive_int, metavar="N", help="val frames"),
            "device": DEVICE,
        },
    )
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
    p.add_argument("--frames", type=positive_int, default=40, help="test frames per level")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the attacks")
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
    p.add_argument(
        "--clean-chroma",
        action="store_true",
        help="also each restorer's output with the clean frame's chroma: how much of the loss is colour",
    )
    p.add_argument(
        "--filters",
        nargs="+",
        metavar="FILTER",
        help="classic filters to compare, of median, bilateral, nlm and nlm-multi (default: all four; "
        "the paper's Table 2 has median bilateral)",
    )
    p.set_defaults(func=_cmd_eval)
    p = sub.add_parser("train-detect", help="train the attack detector: P(attacked) and a level per frame")
    config_flags(
        p,
        DetectConfig,
        {
            "data": DATA,
            "out": OUT,
            "steps": dict(type=positive_int, help="training steps"),
            "batch_size": dict(type=positive_int, help="crops per step"),
            "crop": CROP,
            "lr": dict(type=float, help="peak of the warm-up + cosine schedule"),
            "warmup": WARMUP,
            "attacks": dict(help="attack profile to detect"),
            "seed": dict(type=non_negative_int, help="seed of weights, crops and attacks"),
            "val_frames": dict(type=positive_int, metavar="N", help="val frames per level"),
            "device": DEVICE,
        },
    )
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
    p.add_argument(
        "--detector",
        metavar="DETECT_RUN|FILE.onnx",
        help="restore only the frames this attack detector flags (a train-detect run or its export)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --attack")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (torch only)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_restore)
    p = sub.add_parser("export", help="a restorer or an attack detector as ONNX (dynamic sides), checked")
    p.add_argument(
        "--run", required=True, metavar="RUN_DIR", help="a `driveguard train` or `train-detect` run"
    )
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="the ONNX file to write")
    p.set_defaults(func=_cmd_export)
    p = sub.add_parser("info", help="parameters and multiply-adds of every model")
    p.add_argument("--size", type=size_arg, default=(512, 256), metavar="WxH", help="frame size")
    p.add_argument(
        "--channels", **WIDTHS, default=RESTORER_CHANNELS, help="widths of the models (as `driveguard train`)"
    )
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
    p.add_argument(
        "--channels",
        **WIDTHS,
        default=RESTORER_CHANNELS,
        help="widths of the restorers timed (as `driveguard train`)",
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
        keep_freed_memory()
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError) as err:
        print(f"driveguard {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
