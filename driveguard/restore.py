"""`driveguard restore` and `driveguard export`: a trained restorer in front of a camera.

`restore` streams frames in order from an episode folder, a folder of images or a video
file, carries the previous frame for STAE, and writes a folder of PNGs or an MP4; with
`--attack LEVEL` it first attacks each frame (one attack drawn for the stream, as a
tampered camera would keep it), and `--side-by-side` shows attacked | restored | clean.
A frame whose sides are not multiples of 16 is padded (reflected) and cropped back. With
`--detector` only the frames an attack detector flags are restored; the rest pass through.

`export` writes a restorer as ONNX with dynamic batch, height and width (STAE takes two
inputs, `frame` and `previous`), checked with onnx.checker, and an attack detector (`frame`
in, `p_attacked` and `level_logits` out, its threshold in the metadata) the same way;
`restore --onnx FILE [--detector FILE]` runs them on ONNX Runtime, and that path never
imports torch.
"""

from __future__ import annotations

import os
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from driveguard import seeds
from driveguard.degrade import DEFAULT_PROFILE, sample_attack, to_float, to_uint8
from simdata.classes import colorize
from simdata.dataset.video import VideoWriter

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
# metadata keys of an exported model (what `restore --onnx` checks it is given)
META_MODEL, META_NAME, META_ATTACKS = "driveguard_model", "driveguard_name", "driveguard_attacks"
META_THRESHOLD = "driveguard_threshold"  # a detector's flagging threshold
DETECTOR = "detector"  # META_MODEL of an exported attack detector


# -- input ---------------------------------------------------------------------------------
class Frames:
    """The frames of an episode folder (its rgb/), a folder of images or a video, as RGB uint8."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.files: list[Path] = []
        self.fps = 10.0
        if self.path.is_dir():
            folder = self.path / "rgb" if (self.path / "rgb").is_dir() else self.path
            self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self.files:
                raise ValueError(
                    f"{self.path} holds no images ({', '.join(IMAGE_SUFFIXES)}); give an episode folder, "
                    "a folder of images or a video file"
                )
            self.count = len(self.files)
            first = _image(self.files[0])
        elif self.path.is_file() and self.path.suffix.lower() in VIDEO_SUFFIXES:
            capture = cv2.VideoCapture(str(self.path))
            ok, frame = capture.read() if capture.isOpened() else (False, None)
            if not ok:
                raise ValueError(f"cannot read video {self.path} (not a video OpenCV can decode, or empty)")
            self.fps = capture.get(cv2.CAP_PROP_FPS) or self.fps
            self.count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) or None
            capture.release()
            first = frame[:, :, ::-1]
        elif self.path.exists():
            raise ValueError(
                f"{self.path} is not an image folder or a video ({', '.join(VIDEO_SUFFIXES)}); "
                "give an episode folder, a folder of images or a video file"
            )
        else:
            raise FileNotFoundError(f"{self.path} does not exist")
        self.size = (first.shape[1], first.shape[0])  # W x H

    def __iter__(self) -> Iterator[np.ndarray]:
        if self.files:
            for path in self.files:
                image = _image(path)
                if (image.shape[1], image.shape[0]) != self.size:
                    raise ValueError(
                        f"{path} is {image.shape[1]}x{image.shape[0]}, the first frame "
                        f"{self.size[0]}x{self.size[1]}"
                    )
                yield image
            return
        capture = cv2.VideoCapture(str(self.path))
        try:
            while True:
                ok, frame = capture.read()
                if not ok:
                    return
                yield np.ascontiguousarray(frame[:, :, ::-1])
        finally:
            capture.release()


def _image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"cannot read image {path} (truncated or not an image)")
    return image[:, :, ::-1]


# -- the restorers -------------------------------------------------------------------------
def pad16(image: np.ndarray) -> np.ndarray:
    """(H, W, C) padded at the bottom and right (reflected) to sides divisible by 16."""
    h, w = image.shape[:2]
    return cv2.copyMakeBorder(image, 0, -h % 16, 0, -w % 16, cv2.BORDER_REFLECT)


def _batch(image: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(pad16(image).transpose(2, 0, 1)[None])


class TorchRestorer:
    """A run folder's restorer (best.pt, else last.pt) on torch. On the CPU it runs in
    channels-last memory, as training does: 1.6x the frames/s of STAE at 512x256 there."""

    def __init__(self, run: str | Path, device: str = "cpu") -> None:
        import torch  # noqa: PLC0415 - the ONNX path runs without torch

        from driveguard.loop import pick_device  # noqa: PLC0415 - as torch
        from driveguard.train import load_restorer, memory_format  # noqa: PLC0415 - as torch

        self.torch = torch
        self.device = pick_device(device)
        self.name, self.model, self.attacks = load_restorer(Path(run), self.device)
        self.temporal = self.model.temporal
        self.memory = memory_format(self.device)
        self.model = self.model.to(memory_format=self.memory)

    def _tensor(self, image: np.ndarray):
        return self.torch.from_numpy(_batch(image)).to(self.device, memory_format=self.memory)

    def __call__(self, frame: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
        h, w = frame.shape[:2]
        with self.torch.inference_mode():
            x = self._tensor(frame)
            p = self._tensor(previous) if self.temporal else None
            out = self.model(x, p)[0].float().cpu().numpy()
        return out.transpose(1, 2, 0)[:h, :w]


def _onnx_session(path: str | Path, spin: bool = True):
    """An ONNX Runtime session on the CPU for `path`, and the file's DriveGuard metadata.
    `spin=False` for a session run between another's runs: its threads then sleep when idle
    instead of spinning on the cores the other needs."""
    try:
        import onnxruntime as ort  # noqa: PLC0415 - ONNX Runtime is an optional extra
    except ImportError as err:
        raise ValueError(f"--onnx needs onnxruntime ({err}); pip install -e '.[onnx]'") from None
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; write one with `driveguard export`")
    threads = int(os.environ.get("OMP_NUM_THREADS", "0")) or (os.cpu_count() or 1)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    if not spin:
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ValueError(f"{path} is not an ONNX model ONNX Runtime can load: {str(err)[:200]}") from None
    return session, session.get_modelmeta().custom_metadata_map


class OnnxRestorer:
    """An exported restorer on ONNX Runtime (no torch). `spin=False` where other threads
    work beside it (`restore`'s reading and writing): ONNX Runtime's threads then sleep
    between its operators instead of spinning on the cores those threads need."""

    def __init__(self, path: str | Path, spin: bool = True) -> None:
        self.session, meta = _onnx_session(path, spin)
        inputs = [i.name for i in self.session.get_inputs()]
        if meta.get(META_MODEL) == DETECTOR:
            raise ValueError(
                f"{path} is an attack detector, not a restorer; give it as --detector, and a "
                "restorer as --onnx (`driveguard export --run RESTORER_RUN --out FILE.onnx`)"
            )
        if META_MODEL not in meta or inputs not in (["frame"], ["frame", "previous"]):
            raise ValueError(
                f"{path} is not a DriveGuard restorer (no {META_MODEL} metadata or inputs {inputs}); "
                "export one with `driveguard export --run RUN --out FILE.onnx`"
            )
        self.name, self.attacks = (
            meta.get(META_NAME, meta[META_MODEL]),
            meta.get(META_ATTACKS, DEFAULT_PROFILE),
        )
        self.temporal = inputs == ["frame", "previous"]

    def __call__(self, frame: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
        h, w = frame.shape[:2]
        feeds = {"frame": _batch(frame)}
        if self.temporal:
            feeds["previous"] = _batch(previous)
        return self.session.run(None, feeds)[0][0].transpose(1, 2, 0)[:h, :w]


class OnnxDetector:
    """An exported attack detector on ONNX Runtime (no torch): P(attacked) of a frame, and
    whether that is above the threshold its training chose."""

    def __init__(self, path: str | Path) -> None:
        self.session, meta = _onnx_session(path, spin=False)  # it runs between the restorer's runs
        if meta.get(META_MODEL) != DETECTOR:
            raise ValueError(
                f"{path} is not a DriveGuard attack detector (model {meta.get(META_MODEL)!r}); export "
                "one with `driveguard export --run DETECT_RUN --out FILE.onnx`"
            )
        self.threshold = float(meta[META_THRESHOLD])

    def probability(self, frame: np.ndarray) -> float:
        """P(attacked) of a frame (H, W, 3) in [0, 1]."""
        x = np.ascontiguousarray(frame.transpose(2, 0, 1)[None], dtype=np.float32)
        return float(self.session.run(["p_attacked"], {"frame": x})[0][0])

    def __call__(self, frame: np.ndarray) -> bool:
        return self.probability(frame) > self.threshold


class TorchDetector:
    """A `driveguard train-detect` run's detector on torch, called as OnnxDetector is."""

    def __init__(self, run: str | Path, device: str = "cpu") -> None:
        import torch  # noqa: PLC0415 - the ONNX path runs without torch

        from driveguard.detect import load_detector, predict  # noqa: PLC0415 - as torch
        from driveguard.loop import pick_device  # noqa: PLC0415 - as torch

        self.torch, self.predict, self.device = torch, predict, pick_device(device)
        self.model = load_detector(run, self.device)
        self.threshold = self.model.threshold

    def probability(self, frame: np.ndarray) -> float:
        x = self.torch.from_numpy(np.ascontiguousarray(frame.transpose(2, 0, 1)[None], dtype=np.float32))
        return float(self.predict(self.model, x.to(self.device))[0][0])

    def __call__(self, frame: np.ndarray) -> bool:
        return self.probability(frame) > self.threshold


def load_gate(detector: str | Path | None, device: str = "cpu"):
    """The detector of a `driveguard train-detect` run folder, or of an exported FILE.onnx;
    None for no detector."""
    if detector is None:
        return None
    if Path(detector).suffix.lower() == ".onnx":
        return OnnxDetector(detector)
    return TorchDetector(detector, device)


# -- output --------------------------------------------------------------------------------
class _Writer:
    """PNGs into a folder, or an H.264 MP4 (simdata.dataset.video) that appears only when complete."""

    def __init__(self, out: Path, fps: float) -> None:
        self.out, self.index = out, 0
        if out.is_file() or (out.is_dir() and any(out.iterdir())):
            raise FileExistsError(f"{out} already exists; choose another --out")
        if out.suffix.lower() == ".mp4":
            self.video = VideoWriter(out, fps)
        else:
            self.video = None
            out.mkdir(parents=True, exist_ok=True)

    def write(self, rgb: np.ndarray) -> None:
        if self.video is not None:
            self.video.write(rgb)
        else:
            cv2.imwrite(str(self.out / f"{self.index:06d}.png"), np.ascontiguousarray(rgb[:, :, ::-1]))
        self.index += 1

    def close(self, complete: bool) -> None:
        if self.video is not None:
            self.video.close(complete=complete and self.index > 0)


class Stream:
    """A restorer fed frames in order: it carries the previous (seen) frame for STAE, and the
    first frame of a stream stands in for its own previous one. With a `gate` (a detector), a
    frame it does not flag passes through unchanged; `flagged` counts the frames it flagged."""

    def __init__(self, restorer, gate=None) -> None:
        self.restorer, self.gate, self.previous, self.flagged = restorer, gate, None, 0

    def reset(self) -> None:
        self.previous = None

    def __call__(self, seen: np.ndarray) -> np.ndarray:
        if self.gate is None or self.gate(seen):
            self.flagged += self.gate is not None
            restored = self.restorer(seen, self.previous if self.previous is not None else seen)
        else:
            restored = seen
        self.previous = seen
        return restored


_END = object()


def ahead(items: Iterable, depth: int = 2) -> Iterator:
    """The items of `items` in order, made by a thread of their own up to `depth` ahead of
    the one the caller holds (reading and attacking the next frame while this one is
    restored: OpenCV's decoding and numpy's noise release the GIL). An error making an item
    is raised where that item would have come."""
    source = iter(items)

    def make():
        return next(source, _END)

    with ThreadPoolExecutor(1, thread_name_prefix="restore-read") as pool:
        pending = deque(pool.submit(make) for _ in range(depth))
        while (item := pending.popleft().result()) is not _END:
            pending.append(pool.submit(make))
            yield item


class Behind:
    """Calls made in order by a thread of their own, at most `depth` behind the caller (PNG
    encoding and video writing while the next frame is restored). `wait` finishes them and
    raises the first error one of them met; `close` ends the thread, dropping calls not begun."""

    def __init__(self, depth: int = 2) -> None:
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="restore-write")
        self.pending: deque[Future] = deque()
        self.depth = depth

    def __call__(self, fn: Callable, *args) -> None:
        if len(self.pending) >= self.depth:
            self.pending.popleft().result()
        self.pending.append(self.pool.submit(fn, *args))

    def wait(self) -> None:
        while self.pending:
            self.pending.popleft().result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


def _segmenter(run: str | Path, device: str):
    """frame (H, W, 3) float -> its segmentation in CARLA's colours, (H, W, 3) float."""
    import torch  # noqa: PLC0415 - the ONNX path runs without torch

    from driveguard.segment import load_segnet, predict  # noqa: PLC0415 - as torch

    dev = torch.device(device if device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu"))
    model = load_segnet(run, dev)
    return lambda frame: to_float(colorize(predict(model, frame.astype(np.float32), dev)))


def restore(
    input: str | Path,
    out: str | Path,
    *,
    run: str | Path | None = None,
    onnx: str | Path | None = None,
    attack: int | None = None,
    attacks: str | None = None,
    side_by_side: bool = False,
    seg: str | Path | None = None,
    detector: str | Path | None = None,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
) -> dict:
    """Restore every frame of `input` into `out`; returns frames, frames/s and what was used.

    With `seg` (a `driveguard train-seg` run) each panel of the side-by-side view has its
    segmentation under it (this needs torch, also beside --onnx). With `detector` (a
    `driveguard train-detect` run, or its export as FILE.onnx) only the frames it flags are
    restored; the others are written as they came."""
    if (run is None) == (onnx is None):
        raise ValueError("give exactly one of --run RUN and --onnx FILE")
    if seg is not None and not side_by_side:
        raise ValueError("--seg draws segmentation under the side-by-side panels; add --side-by-side")
    frames = Frames(input)  # a bad input is refused before anything is written
    segment = _segmenter(seg, device) if seg is not None else None
    # frames are read and written by threads beside the restorer's (ahead, Behind)
    restorer = OnnxRestorer(onnx, spin=False) if onnx is not None else TorchRestorer(run, device)
    gate = load_gate(detector, device)
    profile = attacks or restorer.attacks
    stream_attack = None
    rng = seeds.stream(seed, seeds.STREAM_NOISE)
    if attack is not None:
        stream_attack = sample_attack(attack, seeds.stream(seed, seeds.STREAM_ATTACK), profile)

    def seen_frames() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(clean, seen) of each frame in turn; one thread draws the attack's noise, in order."""
        for rgb in frames:
            clean = to_float(rgb)
            yield clean, stream_attack.apply(clean, rng) if stream_attack is not None else clean

    def write(panels: list[np.ndarray]) -> None:
        writer.write(to_uint8(np.concatenate(panels, axis=1) if len(panels) > 1 else panels[0]))

    writer = _Writer(Path(out), frames.fps)
    stream = Stream(restorer, gate)
    started, count, done = time.perf_counter(), 0, False
    behind = Behind()
    try:
        for clean, seen in tqdm(
            ahead(seen_frames()),
            total=frames.count,
            desc="restore",
            unit="frame",
            disable=None if progress else True,
        ):
            restored = stream(seen)
            panels = [restored]
            if side_by_side:
                panels = [seen, restored] + ([clean] if stream_attack is not None else [])
            if segment is not None:
                panels = [np.concatenate([p, segment(p)], axis=0) for p in panels]
            behind(write, panels)
            count += 1
        behind.wait()  # the last frames written, or the error one of them met raised
        done = True
    finally:
        behind.close()
        writer.close(done)
    seconds = time.perf_counter() - started
    return {
        "frames": count,
        "frames_per_s": round(count / max(seconds, 1e-9), 1),
        "restorer": restorer.name,
        "backend": "onnxruntime" if onnx is not None else "torch",
        "attack": None if stream_attack is None else {"level": attack, "profile": profile},
        "segmentation": None if seg is None else str(seg),
        "detector": None if gate is None else {"path": str(detector), "flagged": stream.flagged},
        "out": str(out),
    }


# -- export --------------------------------------------------------------------------------
def export_model(model, path: str | Path, meta: dict[str, str]) -> None:
    """Write `model` (an AE, SCAE or STAE) to `path` as ONNX with `meta` in its metadata.

    The graph is the model's InferenceGraph: the same function, with the last decoder layer
    computed at half resolution (1.6x the frames/s on ONNX Runtime at 512x256)."""
    import torch  # noqa: PLC0415 - the ONNX path runs without torch

    from driveguard.models import InferenceGraph  # noqa: PLC0415 - as torch

    x = torch.rand(1, 3, 128, 256)
    names = ["frame", "previous"] if model.temporal else ["frame"]
    axes = {n: {0: "batch", 2: "height", 3: "width"} for n in [*names, "restored"]}
    with warnings.catch_warnings():
        # forward()'s side check is traced as a constant, as the warning says; the graph
        # takes any size all the same (`restore` pads frames to multiples of 16)
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(
            InferenceGraph(model.eval()),
            (x, x) if model.temporal else (x,),
            str(path),
            input_names=names,
            output_names=["restored"],
            dynamic_axes=axes,
            opset_version=17,
            dynamo=False,  # the TorchScript exporter: no onnxscript needed, dynamic sides kept
        )
    _add_metadata(path, {META_MODEL: type(model).__name__.lower(), **meta})


def export_detector(model, path: str | Path, meta: dict[str, str]) -> None:
    """Write an attack detector (a Detector or the DetectorGraph `load_detector` gives) to
    `path` as ONNX: `frame` (dynamic batch, height and width) in, `p_attacked` (B,) and
    `level_logits` (B, 5) out; its threshold in the metadata."""
    import torch  # noqa: PLC0415 - the ONNX path runs without torch

    from driveguard.detect import DetectorGraph, Probabilities  # noqa: PLC0415 - as torch

    graph = model if isinstance(model, DetectorGraph) else DetectorGraph(model.eval())
    axes = {n: {0: "batch"} for n in ("p_attacked", "level_logits")}
    torch.onnx.export(
        Probabilities(graph),
        (torch.rand(1, 3, 64, 128),),
        str(path),
        input_names=["frame"],
        output_names=["p_attacked", "level_logits"],
        dynamic_axes={"frame": {0: "batch", 2: "height", 3: "width"}, **axes},
        opset_version=17,
        dynamo=False,
    )
    _add_metadata(path, {META_MODEL: DETECTOR, META_THRESHOLD: repr(float(graph.threshold)), **meta})


def _add_metadata(path: str | Path, meta: dict[str, str]) -> None:
    import onnx  # noqa: PLC0415 - onnx is an optional extra

    proto = onnx.load(str(path))
    for key, value in meta.items():
        proto.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))


def export(run: str | Path, out: str | Path) -> Path:
    """Write the run's restorer, or its attack detector, as ONNX (dynamic batch, height and
    width) and check it."""
    import torch  # noqa: PLC0415 - the ONNX path runs without torch

    from driveguard import checkpoint  # noqa: PLC0415 - as torch
    from driveguard.train import load_restorer  # noqa: PLC0415 - as torch

    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise ValueError(f"--out {out} should end in .onnx")
    path = checkpoint.find(Path(run), "checkpoint", "train one with `driveguard train` or `train-detect`")
    if checkpoint.load(path, torch.device("cpu")).get("model_name") == DETECTOR:
        from driveguard.detect import load_detector  # noqa: PLC0415 - as torch

        detector = load_detector(Path(run))
        write = partial(export_detector, detector, meta={META_ATTACKS: detector.attacks})
    else:
        name, model, profile = load_restorer(Path(run), "cpu")
        write = partial(export_model, model, meta={META_NAME: name, META_ATTACKS: profile})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    try:
        write(tmp)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
