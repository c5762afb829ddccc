"""MP4 files that browsers play: H.264 (libx264, yuv420p) through PyAV, written whole or not at all."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np


class VideoWriter:
    """RGB uint8 frames into an H.264 MP4 at `path`.

    The file is written under a temporary name beside `path` and renamed when closed after
    the last frame, so an interrupted run leaves no half-written video; the temporary file
    is removed on an error. Frames of odd width or height are padded by one edge pixel
    (yuv420p needs even sizes). The moov atom is put first (faststart), so a browser can
    start playing before the whole file has loaded.
    """

    def __init__(self, path: str | Path, fps: float, *, crf: int = 23) -> None:
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.name}.partial.mp4")
        self.fps, self.crf = Fraction(fps).limit_denominator(1001), crf
        self.container = av.open(str(self.tmp), mode="w", options={"movflags": "+faststart"})
        self.stream = None
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"a video frame is (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        if h % 2 or w % 2:
            rgb = np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self.stream is None:
            self.stream = self.container.add_stream("libx264", rate=self.fps)
            self.stream.width, self.stream.height = rgb.shape[1], rgb.shape[0]
            self.stream.pix_fmt = "yuv420p"
            self.stream.options = {"crf": str(self.crf), "preset": "veryfast"}
        elif (rgb.shape[1], rgb.shape[0]) != (self.stream.width, self.stream.height):
            raise ValueError(
                f"frame {self.frames} is {w}x{h}, the video is {self.stream.width}x{self.stream.height}"
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        self.container.mux(self.stream.encode(frame))
        self.frames += 1

    def close(self, complete: bool = True) -> Path:
        """Finish the file and move it into place; with `complete` False, remove it instead."""
        try:
            if complete and self.stream is not None:
                self.container.mux(self.stream.encode(None))  # flush the encoder
        finally:
            self.container.close()
        if not (complete and self.frames):
            self.tmp.unlink(missing_ok=True)
            if complete:
                raise ValueError(f"no frames were written to {self.path}")
            return self.path
        self.tmp.replace(self.path)
        return self.path

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, kind, *_) -> None:
        self.close(complete=kind is None)


def read_frames(path: str | Path) -> list[np.ndarray]:
    """Every frame of a video file as RGB uint8 (for tests and small files)."""
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
