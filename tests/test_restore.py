"""`driveguard restore` and `driveguard export`: streams in, PNGs or MP4 out, ONNX parity."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch

from driveguard import seeds
from driveguard.cli import main
from driveguard.degrade import sample_attack, to_float, to_uint8
from driveguard.restore import Behind, Frames, Stream, TorchRestorer, ahead, export, pad16
from driveguard.train import TrainConfig, load_restorer, train


@pytest.fixture(scope="module")
def runs(synthetic_dataset, tmp_path_factory):
    """A tiny dataset and one briefly trained run of each model, each exported to ONNX."""

    root = tmp_path_factory.mktemp("restore")
    data = synthetic_dataset(
        root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]}, frames=8
    )
    for name in ("ae", "scae", "stae"):
        cfg = TrainConfig(
            data=str(data), out=str(root / name), model=name, max_steps=2, batch_size=2, crop=(64, 32),
            val_frames=1, device="cpu",
        )  # fmt: skip
        train(cfg, progress=False)
        export(root / name, root / f"{name}.onnx")
    return root, data


@pytest.mark.parametrize("name", ["ae", "scae", "stae"])
def test_onnx_gives_what_torch_gives_at_two_sizes(runs, name):
    root, _ = runs
    _, model, _ = load_restorer(root / name)
    session = ort.InferenceSession(str(root / f"{name}.onnx"), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    for h, w in ((32, 64), (48, 96)):
        for _ in range(5):  # 10 frames in all
            x, p = (rng.random((1, 3, h, w), dtype=np.float32) for _ in range(2))
            feeds = {"frame": x, "previous": p} if model.temporal else {"frame": x}
            with torch.inference_mode():
                expected = model(torch.from_numpy(x), torch.from_numpy(p) if model.temporal else None).numpy()
            got = session.run(None, feeds)[0]
            assert got.shape == (1, 3, h, w)
            assert np.abs(got - expected).max() <= 1e-4


def test_restore_writes_side_by_side_pngs_and_an_mp4_with_torch_and_onnx(runs, tmp_path, capsys):
    root, data = runs
    episode = data / "episodes" / "town03" / "ep000"
    args = ["restore", "--input", str(episode), "--attack", "3", "--side-by-side", "-q"]
    assert main([*args, "--run", str(root / "stae"), "--out", str(tmp_path / "torch")]) == 0
    assert main([*args, "--onnx", str(root / "stae.onnx"), "--out", str(tmp_path / "onnx")]) == 0
    assert '"backend": "onnxruntime"' in capsys.readouterr().out
    torch_pngs = sorted((tmp_path / "torch").glob("*.png"))
    assert len(torch_pngs) == 8
    for path in torch_pngs:
        a = cv2.imread(str(path)).astype(int)
        b = cv2.imread(str(tmp_path / "onnx" / path.name)).astype(int)
        assert a.shape == (32, 3 * 64, 3)  # attacked | restored | clean
        assert np.abs(a - b).max() <= 1  # the two backends agree to a rounding
    clean = cv2.imread(str(episode / "rgb" / "000004.png"))
    assert np.array_equal(cv2.imread(str(tmp_path / "torch" / "000004.png"))[:, 128:], clean)
    assert main([*args, "--run", str(root / "stae"), "--out", str(tmp_path / "l3.mp4")]) == 0
    video = cv2.VideoCapture(str(tmp_path / "l3.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 8 and int(video.get(cv2.CAP_PROP_FRAME_WIDTH)) == 192
    assert not list(tmp_path.glob(".*partial*"))


def test_frames_read_and_written_by_threads_are_the_stream_restored_in_order(runs, tmp_path):
    root, data = runs
    episode = data / "episodes" / "town03" / "ep000"
    assert main(["restore", "--input", str(episode), "--attack", "3", "--run", str(root / "stae"),
                 "--out", str(tmp_path / "out"), "-q"]) == 0  # fmt: skip
    # the same stream frame by frame in this thread: one attack, its noise drawn in frame order
    restorer = TorchRestorer(root / "stae")
    attack = sample_attack(3, seeds.stream(0, seeds.STREAM_ATTACK), restorer.attacks)
    rng, stream = seeds.stream(0, seeds.STREAM_NOISE), Stream(restorer)
    for i, rgb in enumerate(Frames(episode)):
        expected = to_uint8(stream(attack.apply(to_float(rgb), rng)))
        assert np.array_equal(cv2.imread(str(tmp_path / "out" / f"{i:06d}.png"))[:, :, ::-1], expected), i


def test_ahead_keeps_the_order_and_raises_an_error_where_its_item_was():
    def items():
        yield from range(5)
        raise ValueError("frame 5 is truncated")

    got = []
    with pytest.raises(ValueError, match="frame 5 is truncated"):
        for item in ahead(items(), depth=3):
            got.append(item)
    assert got == [0, 1, 2, 3, 4]
    threads = threading.active_count()
    stream = ahead(iter(range(100)), depth=2)
    assert next(stream) == 0
    stream.close()  # the caller stops early: the reading thread ends with it
    assert threading.active_count() == threads


def test_calls_behind_run_in_order_and_a_failed_write_is_raised():
    done, behind = [], Behind(depth=2)
    for i in range(6):
        behind(done.append, i)
    behind.wait()
    assert done == list(range(6))
    behind(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        behind.wait()
    behind.close()


def test_a_frame_of_another_size_is_padded_and_cropped_back(runs, tmp_path):
    root, _ = runs
    (tmp_path / "in").mkdir()
    rng = np.random.default_rng(1)
    for i in range(3):
        cv2.imwrite(str(tmp_path / "in" / f"{i}.jpg"), rng.integers(0, 256, (40, 70, 3), dtype=np.uint8))
    assert pad16(np.zeros((40, 70, 3), np.float32)).shape == (48, 80, 3)
    assert main(["restore", "--input", str(tmp_path / "in"), "--out", str(tmp_path / "out"),
                 "--run", str(root / "ae"), "-q"]) == 0  # fmt: skip
    out = sorted((tmp_path / "out").glob("*.png"))
    assert len(out) == 3 and all(cv2.imread(str(p)).shape == (40, 70, 3) for p in out)


def test_the_onnx_path_never_imports_torch(runs, tmp_path):
    root, data = runs
    code = (
        "import sys; from driveguard.cli import main; "
        f"rc = main(['restore', '--input', {str(data / 'episodes' / 'town03' / 'ep000')!r}, "
        f"'--out', {str(tmp_path / 'o')!r}, '--onnx', {str(root / 'ae.onnx')!r}, '-q']); "
        "assert rc == 0 and 'torch' not in sys.modules, sorted(m for m in sys.modules if 'torch' in m)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    assert len(list((tmp_path / "o").glob("*.png"))) == 8


def test_bad_inputs_are_named_and_nothing_is_written(runs, tmp_path, capsys):
    root, data = runs
    (tmp_path / "broken.mp4").write_bytes(b"not a video at all")
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("hello")
    other = tmp_path / "other.onnx"
    torch.onnx.export(torch.nn.Conv2d(3, 3, 1), (torch.rand(1, 3, 16, 16),), str(other), dynamo=False)
    episode = str(data / "episodes" / "town03" / "ep000")
    cases = [
        (["--input", str(tmp_path / "broken.mp4"), "--run", str(root / "ae")], "cannot read video"),
        (["--input", str(tmp_path / "empty"), "--run", str(root / "ae")], "holds no images"),
        (
            ["--input", str(tmp_path / "notes.txt"), "--run", str(root / "ae")],
            "is not an image folder or a video",
        ),
        (["--input", episode, "--onnx", str(other)], "is not a DriveGuard restorer"),
        (["--input", episode], "give exactly one of --run RUN and --onnx FILE"),
    ]
    for args, message in cases:
        assert main(["restore", *args, "--out", str(tmp_path / "out"), "-q"]) == 2, args
        assert message in capsys.readouterr().err, args
        assert not (tmp_path / "out").exists(), args
    assert main(["export", "--run", str(root / "ae"), "--out", str(tmp_path / "m.txt")]) == 2
    assert "should end in .onnx" in capsys.readouterr().err


def test_bench_times_onnx_runtime_beside_torch():
    from driveguard.bench import run_bench

    rates = run_bench(64, 32, repeats=1)["frames_per_s"]
    rows = {"stae b1", "stae b1 ort", "detector b1", "detector b1 ort", "detector b8 ort"}
    assert rows <= set(rates) and all(rates[row] > 0 for row in rows)


def test_bench_times_the_restorers_at_the_widths_asked(monkeypatch):
    from driveguard import bench

    built, get_model = [], bench.get_model

    def recording(name, **args):
        built.append(args["channels"])
        return get_model(name, **args)

    monkeypatch.setattr(bench, "get_model", recording)
    result = bench.run_bench(64, 32, repeats=1, channels=(8, 16, 24, 32))
    assert result["channels"] == [8, 16, 24, 32] and set(built) == {(8, 16, 24, 32)}
    assert len(built) == 4  # AE, SCAE and STAE on torch, STAE for ONNX Runtime
    assert "restorers 8x16x24x32 channels" in bench.format_report(result)


def test_bench_times_its_rows_in_interleaved_rounds():
    from driveguard.bench import _time

    order = []
    calls = {"a": (lambda: order.append("a"), 1), "b": (lambda: order.append("b"), 2)}
    seconds = _time(calls, rounds=2, warm_s=0)
    # every round runs each row in turn: three untimed calls, then its timed ones
    assert order == (["a"] * 4 + ["b"] * 5) * 2
    assert set(seconds) == {"a", "b"} and all(s >= 0 for s in seconds.values())


def test_bench_warms_each_row_up_for_a_while_before_timing_it():
    from driveguard.bench import _time

    order = []

    def slow():
        order.append("slow")
        time.sleep(0.01)

    _time({"slow": (slow, 1), "fast": (lambda: order.append("fast"), 1)}, rounds=1, warm_s=0.05)
    # untimed calls of at least 0.01 s each until 0.05 s have passed (3 at the least, 5 at the
    # most), then one timed; the fast row is called far more than 3 times in its 0.05 s
    assert 4 <= order.count("slow") <= 6 and order.count("fast") > 10
    assert order.index("fast") == order.count("slow")  # all of a row's calls before the next row


def test_bench_times_onnx_runtime_in_the_rounds_of_the_same_torch_model(monkeypatch):
    from driveguard import bench

    timed_together, rates = [], bench._rates

    def recording(calls, rounds):
        timed_together.append(set(calls))
        return rates(calls, rounds)

    monkeypatch.setattr(bench, "_rates", recording)
    bench.run_bench(64, 32, repeats=1, channels=(8, 16, 24, 32))
    restorers = next(keys for keys in timed_together if "stae b1" in keys)
    detectors = next(keys for keys in timed_together if "detector b1" in keys)
    assert "stae b1 ort" in restorers and {"detector b1 ort", "detector b8 ort"} <= detectors


def test_restore_draws_each_panels_segmentation_under_it(runs, tmp_path, capsys):
    from driveguard.segment import SegConfig, load_segnet, predict, train_seg
    from simdata.classes import colorize

    root, data = runs
    seg = tmp_path / "seg"
    train_seg(SegConfig(data=str(data), out=str(seg), max_steps=1, batch_size=2, crop=(64, 32), val_frames=1,
                        device="cpu"), progress=False)  # fmt: skip
    episode = data / "episodes" / "town03" / "ep000"
    args = ["restore", "--input", str(episode), "--run", str(root / "stae"), "--attack", "2", "-q"]
    assert main([*args, "--side-by-side", "--seg", str(seg), "--out", str(tmp_path / "seg_pngs")]) == 0
    out = cv2.imread(str(tmp_path / "seg_pngs" / "000003.png"))[:, :, ::-1]
    assert out.shape == (64, 3 * 64, 3)  # attacked | restored | clean, each above its segmentation
    clean = cv2.imread(str(episode / "rgb" / "000003.png"))[:, :, ::-1]
    expected = colorize(predict(load_segnet(seg, torch.device("cpu")), clean.astype(np.float32) / 255, "cpu"))
    assert np.array_equal(out[:32, 128:], clean) and np.array_equal(out[32:, 128:], expected)
    assert main([*args, "--seg", str(seg), "--out", str(tmp_path / "no")]) == 2
    assert "add --side-by-side" in capsys.readouterr().err and not (tmp_path / "no").exists()
