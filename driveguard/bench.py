"""`driveguard bench`: restoration frames/s at 512x256 for every model, batch 1 and 8, beside the filters."""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from collections.abc import Callable

import cv2
import numpy as np
import torch

from driveguard.data import RestorationFrames
from driveguard.detect import Detector, DetectorGraph
from driveguard.losses import get_loss
from driveguard.memory import keep_freed_memory
from driveguard.metrics import image_metrics
from driveguard.models import CHANNELS, MODELS, get_model
from driveguard.train import StepSampler, autocast_dtype, cpu_has_bf16, step_batches, to_device, train_step


def _malloc() -> str:
    """Keep freed memory for reuse as the `driveguard` command does (driveguard.memory), so a
    benchmark called from Python runs as the command's; which of keep or system is in force."""
    return "keep" if keep_freed_memory() else "system"


# Untimed calls before a row's timed ones: at least 3, and for at least this long. After a row
# of the other runtime its thread pool is still spinning for a few milliseconds (GNU OpenMP's
# under torch spins 300,000 times before it sleeps, ONNX Runtime's likewise), and a row timed
# then would share the two cores with it (the attack detector's 0.6 ms on ONNX Runtime came out
# at a third to a half of its rate beside torch's rows).
WARM_S = 0.05


def _time(
    calls: dict[str, tuple[Callable[[], object], int]], rounds: int, warm_s: float = WARM_S
) -> dict[str, float]:
    """Seconds a call of each of `calls` (key: (function, calls timed per round)) takes, the
    median over `rounds` rounds. Each round runs every function in turn, so that a change in
    the machine's speed (this kind of machine drifts by 2x within minutes) falls on all of them
    alike and none is favoured by when it ran (timed one after another, the first model came
    out at a third of its speed). Each function runs untimed before its timed calls, at least 3
    times and for at least `warm_s` seconds: after another model or batch size the first calls
    are slower (caches, thread pools spinning or asleep, buffers of another size), as they are
    not in a stream of frames."""
    times: dict[str, list[float]] = {key: [] for key in calls}
    for _ in range(rounds):
        for key, (fn, n) in calls.items():
            warm_until, warm_calls = time.perf_counter() + warm_s, 0
            while warm_calls < 3 or time.perf_counter() < warm_until:
                fn()
                warm_calls += 1
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            times[key].append((time.perf_counter() - t0) / n)
    return {key: statistics.median(t) for key, t in times.items()}


def _rates(calls: dict[str, tuple[Callable[[], object], int, int]], rounds: int) -> dict[str, float]:
    """Frames/s of each of `calls` (key: (function, frames a call, calls per round))."""
    seconds = _time({key: (fn, n) for key, (fn, _, n) in calls.items()}, rounds)
    return {key: round(calls[key][1] / seconds[key], 1) for key in calls}


@torch.no_grad()
def run_bench(
    width: int = 512, height: int = 256, repeats: int = 5, channels: tuple[int, ...] = CHANNELS
) -> dict:
    """Frames/s of every restorer (at `channels`' widths), the attack detector and the filters."""
    result: dict = {
        "size": f"{width}x{height}",
        "channels": list(channels),
        "threads": torch.get_num_threads(),
        "malloc": _malloc(),
        "frames_per_s": {},
    }
    # ONNX Runtime's sessions are made first, and their rows timed in the same rounds as the
    # torch rows of the same model, so that the two are compared on the same minutes
    onnx_calls = _onnx_runtime_calls(width, height, channels)
    calls = {}
    for name in MODELS:
        model = get_model(name, channels=channels).eval().to(memory_format=torch.channels_last)
        for batch in (1, 8):
            x = torch.rand(batch, 3, height, width).to(memory_format=torch.channels_last)
            prev = x if model.temporal else None
            calls[f"{name} b{batch}"] = (lambda m=model, x=x, p=prev: m(x, p), batch, 1)
            if f"{name} b{batch} ort" in onnx_calls:
                calls[f"{name} b{batch} ort"] = onnx_calls[f"{name} b{batch} ort"]
    result["frames_per_s"].update(_rates(calls, repeats))
    detector = DetectorGraph(Detector().eval())  # as load_detector gives it
    calls = {}
    for batch in (1, 8):
        x = torch.rand(batch, 3, height, width)
        calls[f"detector b{batch}"] = (lambda d=detector, x=x: d(x), batch, 4)
        if f"detector b{batch} ort" in onnx_calls:
            calls[f"detector b{batch} ort"] = onnx_calls[f"detector b{batch} ort"]
    result["frames_per_s"].update(_rates(calls, repeats))
    img = (np.random.default_rng(0).random((height, width, 3)) * 255).astype(np.uint8)
    filters = {
        "median 3x3": (lambda: cv2.medianBlur(img, 3), 1, 4),
        "bilateral d=9": (lambda: cv2.bilateralFilter(img, 9, 75, 75), 1, 4),
    }
    result["frames_per_s"].update(_rates(filters, repeats))
    return result


def _onnx_runtime_calls(
    width: int, height: int, channels: tuple[int, ...]
) -> dict[str, tuple[Callable[[], object], int, int]]:
    """`_rates`' calls of STAE at batch 1, and of the attack detector at batch 1 and 8, on ONNX
    Runtime, exported from untrained weights as the torch rows are; none without the onnx
    extra."""
    try:
        import onnxruntime as ort  # noqa: PLC0415 - ONNX Runtime is an optional extra
    except ImportError:
        return {}
    from driveguard.restore import export_detector, export_model  # noqa: PLC0415 - needs the onnx extra

    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as folder:
        export_model(get_model("stae", channels=channels), f"{folder}/stae.onnx", {})
        export_detector(Detector(), f"{folder}/detector.onnx", {})
        stae, detector = (
            ort.InferenceSession(f"{folder}/{name}.onnx", options, providers=["CPUExecutionProvider"])
            for name in ("stae", "detector")
        )
    x = np.random.default_rng(0).random((8, 3, height, width), dtype=np.float32)
    calls = {"stae b1 ort": (lambda: stae.run(None, {"frame": x[:1], "previous": x[:1]}), 1, 1)}
    for batch in (1, 8):
        frames = np.ascontiguousarray(x[:batch])
        calls[f"detector b{batch} ort"] = (lambda f=frames: detector.run(None, {"frame": f}), batch, 4)
    return calls


def format_report(result: dict) -> str:
    widths = "x".join(map(str, result["channels"]))
    lines = [
        f"driveguard bench {result['size']}, restorers {widths} channels, {result['threads']} threads, "
        f"malloc: {result['malloc']}"
    ]
    lines += [f"  {k:14s} {v:8.1f} frames/s" for k, v in result["frames_per_s"].items()]
    lines.append(json.dumps(result, sort_keys=True))
    return "\n".join(lines)


def train_bench(
    data: str,
    *,
    model: str = "stae",
    crop: tuple[int, int] = (256, 128),
    batch_size: int = 8,
    steps: int = 30,
    repeats: int = 3,
    setups: tuple[tuple[int, str, int | None], ...] | None = None,
) -> dict:
    """Training images/s (samples made, forward, SSIM-MSE, backward, Adam) per (workers,
    precision, threads making samples in this process: None for step_batches' default).

    Each repeat runs every setup once, in turn, so that their ratios come from one stretch
    of time on a noisy machine; the median of the repeats is reported. By default: fp32 without
    and with a worker process, with samples made by one thread, and bf16 where the CPU
    computes it natively (emulated, it runs at a tenth of fp32's speed and only lengthens the
    benchmark).
    """
    if setups is None:
        setups = ((0, "fp32", None), (0, "fp32", 1), (1, "fp32", None))
        setups += ((0, "bf16", None),) if cpu_has_bf16() else ()
    malloc = _malloc()  # before the first step, as the command line does
    device = torch.device("cpu")
    temporal = get_model(model).temporal
    warm = 3
    runs: dict[str, list[float]] = {}
    for _ in range(repeats):
        for workers, precision, threads in setups:
            # training after its first epoch: the first n items' frames are decoded already,
            # and the steps draw from those items only
            frames = RestorationFrames(data, "train", temporal=temporal, crop=crop, augment=True, cache=True)
            n = min(len(frames), (warm + steps) * batch_size * 2)
            for episode, index in frames.items[:n]:
                for i in (index - 1, index) if temporal else (index,):
                    frames.cache.load(episode, i)
            torch.manual_seed(0)
            net = get_model(model).to(memory_format=torch.channels_last).train()
            optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
            scaler = torch.amp.GradScaler("cuda", enabled=False)
            dtype = autocast_dtype(precision, device)
            sampler = StepSampler(0, 0, warm + steps, max(1, n // batch_size), n, batch_size)
            started = None
            for k, batch in enumerate(step_batches(frames, sampler, workers, threads)):
                if k == warm:  # worker start-up and first allocations are not timed
                    started = time.perf_counter()
                train_step(
                    net, to_device(batch, device), optimizer, scaler, get_loss("ssim-mse"), dtype, 1e-3
                )
            seconds = time.perf_counter() - started
            name = f"workers={workers} {precision}" + (f" {threads} thread" if threads else "")
            runs.setdefault(name, []).append(steps * batch_size / seconds)
    result = {
        "model": model,
        "crop": f"{crop[0]}x{crop[1]}",
        "batch_size": batch_size,
        "threads": torch.get_num_threads(),
        "malloc": malloc,
        "images_per_s": {k: round(statistics.median(v), 1) for k, v in runs.items()},
        "runs": {k: [round(x, 1) for x in v] for k, v in runs.items()},
    }
    base = next(iter(result["images_per_s"].values()))
    result["speedup"] = {k: round(v / base, 2) for k, v in result["images_per_s"].items()}
    return result


def format_train_report(result: dict) -> str:
    repeats = len(next(iter(result["runs"].values())))
    lines = [
        f"driveguard bench --train: {result['model']} at {result['crop']} crops, "
        f"batch {result['batch_size']}, {result['threads']} threads, malloc: {result['malloc']} "
        f"(median of {repeats} runs)"
    ]
    for k, v in result["images_per_s"].items():
        lines.append(f"  {k:25s} {v:6.1f} images/s  x{result['speedup'][k]:.2f}  runs {result['runs'][k]}")
    lines.append(json.dumps(result, sort_keys=True))
    return "\n".join(lines)


GUARD_KINDS = ("plain", "attacked", "guarded")


def env_bench(
    env: str = "town",
    *,
    run: str | None = None,
    onnx: str | None = None,
    town: str | None = None,
    scenario: str = "highway",
    level: int = 3,
    size: tuple[int, int] = (256, 128),
    steps: int = 20,
    repeats: int = 3,
) -> dict:
    """Steps/s of a simdata environment plain, under an attack (AttackObservation at `level`)
    and attacked then restored (GuardObservation with `run` or `onnx`), interleaved over
    `repeats` runs of `steps` timed steps after a reset; and the PSNR of the attacked and of
    the guarded frame against the clean one, averaged over the steps."""
    import gymnasium as gym  # noqa: PLC0415 - only for --env

    import simdata.envs  # noqa: F401, PLC0415 - registers the environments
    from driveguard.envs import AttackObservation, GuardObservation  # noqa: PLC0415 - only for --env

    if env not in ("town", "highway3d"):
        raise ValueError(f"unknown environment {env!r}; use town or highway3d")
    if (run is None) == (onnx is None):
        raise ValueError("give the restorer: --run RUN_DIR or --onnx FILE.onnx")

    def make(kind: str) -> gym.Env:
        if env == "town":
            where = {"town": town} if town else {}
            base = gym.make("simdata/Town-v0", size=size, **where)
        else:
            base = gym.make("simdata/Highway3D-v0", scenario=scenario, size=size)
        if kind == "plain":
            return base
        attacked = AttackObservation(base, level=level)
        return attacked if kind == "attacked" else GuardObservation(attacked, run=run, onnx=onnx)

    times: dict[str, list[float]] = {k: [] for k in GUARD_KINDS}
    psnr: dict[str, list[float]] = {"attacked": [], "guarded": []}
    for r in range(repeats):
        for kind in GUARD_KINDS:
            e = make(kind)
            try:
                e.reset(seed=r)
                t0 = time.perf_counter()
                for _ in range(steps):
                    obs, _, terminated, truncated, _ = e.step(1)  # IDLE: keep lane and speed
                    if kind == "guarded" and r == 0:  # the quality, from the first run
                        clean = e.env.clean.astype(np.float32) / 255
                        for key, frame in (("attacked", e.seen), ("guarded", obs["rgb"])):
                            psnr[key].append(image_metrics(frame.astype(np.float32) / 255, clean)["psnr"])
                    if terminated or truncated:
                        e.reset(seed=r + 100)
                times[kind].append(steps / (time.perf_counter() - t0))
            finally:
                e.close()
    return {
        "env": env,
        "size": f"{size[0]}x{size[1]}",
        "level": level,
        "steps": steps,
        "restorer": str(onnx or run),
        "steps_per_s": {k: round(statistics.median(v), 2) for k, v in times.items()},
        "runs": {k: [round(x, 2) for x in v] for k, v in times.items()},
        "psnr_db": {k: round(float(np.mean(v)), 2) for k, v in psnr.items() if v},
    }


def format_env_report(result: dict) -> str:
    r = result
    s = r["steps_per_s"]
    return (
        f"driveguard bench --env {r['env']} {r['size']}, level {r['level']}, {r['restorer']} "
        f"(median of {len(r['runs']['plain'])} runs of {r['steps']} steps): plain {s['plain']}, "
        f"attacked {s['attacked']}, guarded {s['guarded']} steps/s; PSNR attacked "
        f"{r['psnr_db']['attacked']} dB, guarded {r['psnr_db']['guarded']} dB\n"
        + json.dumps(r, sort_keys=True)
    )
