"""simdata.dataset.video: H.264 MP4s that browsers play, written whole or not at all."""

from __future__ import annotations

import numpy as np
import pytest

from simdata.dataset.video import VideoWriter, read_frames


def _frames(n: int, h: int = 32, w: int = 48) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(h // 8, w // 8, 3), dtype=np.uint8)
    return [np.roll(np.kron(base, np.ones((8, 8, 1), np.uint8)), 8 * k, axis=1) for k in range(n)]


def test_frames_come_back_in_order_and_close_to_what_was_written(tmp_path):
    frames = _frames(6)
    with VideoWriter(tmp_path / "a.mp4", fps=10) as video:
        for f in frames:
            video.write(f)
    back = read_frames(tmp_path / "a.mp4")
    assert len(back) == 6
    errors = [np.abs(b.astype(int) - f.astype(int)).mean() for b, f in zip(back, frames)]
    assert max(errors) < 12  # lossy, but each frame is itself and not its neighbour
    assert all(
        np.abs(back[k].astype(int) - frames[k + 1].astype(int)).mean() > 2 * errors[k] for k in range(5)
    )


def test_odd_sizes_are_padded_to_even(tmp_path):
    with VideoWriter(tmp_path / "odd.mp4", fps=5) as video:
        video.write(np.full((31, 47, 3), 128, np.uint8))
    (frame,) = read_frames(tmp_path / "odd.mp4")
    assert frame.shape == (32, 48, 3)


def test_an_interrupted_video_leaves_no_file(tmp_path):
    with pytest.raises(RuntimeError), VideoWriter(tmp_path / "b.mp4", fps=10) as video:
        video.write(_frames(1)[0])
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_bad_frames_are_named(tmp_path):
    with pytest.raises(ValueError, match="fps must be > 0"):
        VideoWriter(tmp_path / "c.mp4", fps=0)
    with (
        pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"),
        VideoWriter(tmp_path / "d.mp4", fps=10) as video,
    ):
        video.write(np.zeros((8, 8), np.uint8))
    with (
        pytest.raises(ValueError, match="is 16x8, the video is 8x8"),
        VideoWriter(tmp_path / "e.mp4", fps=10) as v,
    ):
        v.write(np.zeros((8, 8, 3), np.uint8))
        v.write(np.zeros((8, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
